"""``nashlab ui`` for real: the MLflow server over a toy training's store, the link it prints, Ctrl-C."""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from service.cli import main

ROOT = Path(__file__).resolve().parents[2]


def _post(url: str, body: dict) -> dict:
    request = urllib.request.Request(url, data=json.dumps(body).encode(), method="POST",
                                     headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(request, timeout=10) as answer:
        return json.load(answer)


def _lines(stream, into: queue.Queue) -> None:
    for line in stream:
        into.put(line.rstrip("\n"))


@pytest.mark.slow
def test_ui_opens_the_runs_table_of_the_work_directory_and_stops_on_ctrl_c(tmp_path):
    import optuna

    from sweeps.study import default_storage, open_storage

    workdir, cwd = tmp_path / "work", tmp_path / "cwd"
    cwd.mkdir()
    assert main(["train", "toy/sl", "--workdir", str(workdir), "--set", "trainer.max_steps=2"]) == 0
    optuna.create_study(study_name="tiny-study", storage=open_storage(default_storage(workdir)))
    client = MlflowClient(tracking_uri=f"sqlite:///{workdir / 'mlflow.db'}")
    experiment = client.get_experiment_by_name("nashlab")
    (run,) = client.search_runs([experiment.experiment_id])

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("MLFLOW_TRACKING_URI", None)
    with open(tmp_path / "ui.err", "w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "service.cli", "ui", "--workdir", str(workdir), "--port", "0"],
                                cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=err, text=True)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=_lines, args=(proc.stdout, lines), daemon=True).start()
    try:
        printed, deadline = [], time.monotonic() + 90
        while not any(line.startswith("Ctrl-C") for line in printed):
            assert time.monotonic() < deadline and proc.poll() is None, (printed, (tmp_path / "ui.err").read_text())
            try:
                printed.append(lines.get(timeout=1))
            except queue.Empty:
                pass
        link = next(line for line in printed if line.startswith("open: ")).removeprefix("open: ")
        base, fragment = link.split("/#/", 1)
        assert base.startswith("http://127.0.0.1:")
        # the runs table of the experiment, in the Model training view (not the GenAI onboarding page)
        assert fragment == f"experiments/{experiment.experiment_id}/runs?workflowType=machine_learning"
        with urllib.request.urlopen(base + "/", timeout=10) as page:
            assert page.status == 200 and b"<html" in page.read().lower()
        listed = _post(f"{base}/api/2.0/mlflow/runs/search", {"experiment_ids": [experiment.experiment_id]})
        assert [r["info"]["run_id"] for r in listed["runs"]] == [run.info.run_id]
        journal = workdir / "optuna" / "journal.log"
        assert any("tiny-study" in line for line in printed)
        assert any(line.strip().startswith("optuna-dashboard ") and line.endswith(str(journal)) for line in printed)

        proc.send_signal(signal.SIGINT)  # Ctrl-C
        assert proc.wait(30) == 0
        try:
            urllib.request.urlopen(base + "/health", timeout=2)
            raise AssertionError("the MLflow server still answers after Ctrl-C")
        except OSError:
            pass
    finally:
        if proc.poll() is None:  # a failed check: SIGTERM stops the server with it, as Ctrl-C does
            proc.terminate()
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(10)
    assert list(cwd.iterdir()) == []  # nothing written where the command ran


def test_ui_without_a_store_is_a_one_line_error_and_creates_nothing(tmp_path, capsys):
    missing = tmp_path / "missing"
    assert main(["ui", "--workdir", str(missing)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"nashlab ui: error: --workdir: no MLflow store (mlflow.db) in {missing}") and \
        err.count("\n") == 1, err
    assert not missing.exists()
