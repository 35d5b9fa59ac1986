"""nashlab sweeps: Optuna studies and equal-budget comparisons over :func:`training.fit.fit` (one trial, one
training run): spec cells and search spaces, the study's storage, workers and their supervisor, pruning, the
MLflow parent run of a study."""
