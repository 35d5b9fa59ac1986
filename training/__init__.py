"""nashlab training: one training run (:func:`training.fit.fit`), its MLflow tracking (:mod:`training.tracking`),
resume checks (:mod:`training.resume`) and signal handling (:mod:`training.interrupt`). ``nashlab train``,
sweeps, comparisons, benchmarks and tests all train through :func:`training.fit.fit`."""
