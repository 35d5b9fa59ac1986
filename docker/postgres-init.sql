-- The second database: MLflow's backend store (POSTGRES_DB creates the first, Optuna's).
CREATE DATABASE mlflow;
