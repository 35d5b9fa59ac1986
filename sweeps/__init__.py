"""nashlab sweeps: one training run (:mod:`sweeps.fit`), its MLflow tracking (:mod:`sweeps.tracking`), resume
checks (:mod:`sweeps.resume`) and signal handling (:mod:`sweeps.interrupt`); sweeps and comparisons build on
:func:`sweeps.fit.fit`."""
