"""The interchange value model as an MLflow model (``mlflow.pyfunc``), so that the MLflow UI, the model registry
and ``mlflow.pyfunc.load_model("models:/NAME/VERSION")`` know it.

Its one artifact is the TorchScript file that ``nashlab train`` exports (``value_model.pt``, see
:mod:`modules.export`); ``predict`` takes a DataFrame with a column ``t`` (seconds since the start) and one
column per state component (the game's state names) and returns a DataFrame of ``V1`` and ``V2`` (physical
units, ``V = -cost``). ``nashlab evaluate --model models:/NAME/VERSION`` does not go through this wrapper: it
loads the registered version's run and its TorchScript file directly.

It is logged "from code" (MLflow copies this file into the model and runs it on load; ``set_model`` below
names the model), so nothing is pickled. No ``from __future__ import annotations``: MLflow reads ``predict``'s
type hints (a DataFrame in and out) when the class is defined, and warns on every train and load without them.
"""

import mlflow.models
import mlflow.pyfunc
import pandas as pd

ARTIFACT_KEY = "value_model"


class ValueModelPyfunc(mlflow.pyfunc.PythonModel):
    def load_context(self, context) -> None:
        from modules.export import load_value_model

        self.model = load_value_model(context.artifacts[ARTIFACT_KEY])
        self.state_names = str(self.model.state_names).split(",")

    def predict(self, context, model_input: pd.DataFrame, params=None) -> pd.DataFrame:
        import torch

        dtype = next(self.model.parameters()).dtype
        t = torch.tensor(model_input["t"].to_numpy(), dtype=dtype)
        x = torch.tensor(model_input[self.state_names].to_numpy(), dtype=dtype)
        with torch.no_grad():
            values = self.model(t, x).numpy()
        return pd.DataFrame({"V1": values[:, 0], "V2": values[:, 1]}, index=model_input.index)


mlflow.models.set_model(ValueModelPyfunc())
