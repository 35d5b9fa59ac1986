"""MLflow as its users know it, on real stores: every config field a param once; the value model registered as
an MLflow model that ``nashlab evaluate --model models:/...`` loads; the run's description and a unique name;
``MLFLOW_TRACKING_URI`` honoured (the flag wins); with ``mlflow server --serve-artifacts`` every artifact goes
through the server; ``evaluate`` and ``report`` fail in seconds on an unreachable server and mark a ``kill -9``-ed
training's run FAILED."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mlflow import MlflowClient

from configs.tracking_store import FAILED_REASON
from games.registry import make_game
from service.cli import main

ROOT = Path(__file__).resolve().parents[2]
PRESET = "intersection/sl-reference"
QUICK = ["trainer.max_steps=2", "trainer.validate_every_steps=2", "trainer.log_every_steps=1",
         "data.validation_share=0.34", "trainer.cpu_threads=1"]


def _env(**extra) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT), **extra}
    if "MLFLOW_TRACKING_URI" not in extra:
        env.pop("MLFLOW_TRACKING_URI", None)
    return env


def _cli(*argv, env=None, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "service.cli", *argv], env=env or _env(), cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def _runs(uri: str) -> list:
    client = MlflowClient(uri)
    return client.search_runs([e.experiment_id for e in client.search_experiments()])


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def starts_csv(tmp_path_factory) -> Path:
    """Two Case-1 starts from X_GT as an initial-states CSV (evaluation without ground truth)."""
    game = make_game("intersection", types=("a", "a"))
    path = tmp_path_factory.mktemp("starts") / "starts.csv"
    pd.DataFrame(game.sample("gt", 2, np.random.default_rng(0)), columns=game.state_names).to_csv(path, index=False)
    return path


def test_a_trained_run_logs_params_once_and_registers_a_model_that_evaluate_loads(intersection_data, workdir,
                                                                                 starts_csv, capsys, monkeypatch):
    import mlflow.pyfunc

    uri = f"sqlite:///{workdir / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)  # registering must leave it as it was, for the next run
    elsewhere = workdir.parent / "cwd"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert main(["train", PRESET, "--data", str(intersection_data), "--workdir", str(workdir), "--set", *QUICK]) == 0
    assert os.environ["MLFLOW_TRACKING_URI"] == uri
    assert not list(elsewhere.iterdir())  # nothing (no ./mlruns) in the directory the command ran in
    (run,) = _runs(uri)
    run_id, params, tags = run.info.run_id, run.data.params, run.data.tags
    assert not [k for k in params if k.startswith("config")], sorted(params)  # Lightning's copy is gone
    assert params["network.width"] and params["trainer.max_steps"] == "2"
    assert tags["mlflow.runName"] == f"intersection-sl-reference-s0-{run_id[:6]}"
    note = tags["mlflow.note.content"]
    assert all(word in note for word in ("SL", "intersection", "a,a", PRESET, str(intersection_data), "2 steps"))
    name = "nashlab-intersection-a_a-sl"
    assert tags["nashlab.registered_model"] == f"models:/{name}/1"
    client = MlflowClient(uri)
    version = client.get_model_version(name, "1")
    assert version.run_id == run_id
    # the logged model belongs to the run's experiment (the Models tab of `nashlab`, not of Default), its
    # files in the work directory's artifact store
    (logged,) = client.search_logged_models(experiment_ids=[run.info.experiment_id])
    assert run.info.experiment_id != "0" and logged.source_run_id == run_id
    assert not client.search_logged_models(experiment_ids=["0"])
    assert logged.artifact_location.startswith(workdir.as_uri()) or \
        logged.artifact_location.startswith(str(workdir)), logged.artifact_location
    client.set_registered_model_alias(name, "champion", "1")

    # the MLflow model itself: a signature over t and the state names, V1 and V2 out
    model = mlflow.pyfunc.load_model(f"models:/{name}/1")  # through $MLFLOW_TRACKING_URI, as MLflow users do
    assert model.metadata.signature.inputs.input_names() == ["t", "d1", "v1", "d2", "v2"]
    starts = pd.read_csv(starts_csv).assign(t=0.0)
    values = model.predict(starts[["t", "d1", "v1", "d2", "v2"]])
    assert list(values.columns) == ["V1", "V2"] and len(values) == 2 and np.isfinite(values.to_numpy()).all()

    capsys.readouterr()
    for spec in (f"models:/{name}/1", f"models:/{name}@champion"):
        assert main(["evaluate", "--model", spec, "--initial-states", str(starts_csv), "--workdir", str(workdir),
                     "--no-figure"]) == 0
        out = capsys.readouterr().out
        assert out.startswith(f"{spec} SL a,a on ") and f"logged to run {run_id}" in out, out
    assert main(["evaluate", "--model", f"models:/{name}/7", "--initial-states", str(starts_csv), "--workdir",
                 str(workdir)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"nashlab evaluate: error: model: no registered model version models:/{name}/7"), err


@pytest.mark.slow
def test_mlflow_tracking_uri_is_honoured_and_the_flag_wins(workdir, tmp_path):
    env_store, flag_store = tmp_path / "env.db", tmp_path / "flag.db"
    env = _env(MLFLOW_TRACKING_URI=f"sqlite:///{env_store}")
    train = ["train", "toy/sl", "--workdir", str(workdir), "--set", "trainer.max_steps=2"]
    first = _cli(*train, env=env)
    assert first.returncode == 0, first.stderr
    assert len(_runs(f"sqlite:///{env_store}")) == 1 and not (workdir / "mlflow.db").exists()
    second = _cli(*train, "--tracking-uri", f"sqlite:///{flag_store}", env=env)
    assert second.returncode == 0, second.stderr
    assert len(_runs(f"sqlite:///{flag_store}")) == 1 and len(_runs(f"sqlite:///{env_store}")) == 1


def test_runs_in_one_process_each_go_to_their_own_work_directory(tmp_path):
    """Lightning's logger sets MLflow's global URI (and so $MLFLOW_TRACKING_URI): a second run of the same
    process (a sweep's trial, a script) must still go to its own --workdir, not to the first run's store."""
    for name in ("first", "second"):
        assert main(["train", "toy/sl", "--workdir", str(tmp_path / name), "--set", "trainer.max_steps=2"]) == 0
        assert "MLFLOW_TRACKING_URI" not in os.environ
    assert [len(_runs(f"sqlite:///{tmp_path / name / 'mlflow.db'}")) for name in ("first", "second")] == [1, 1]


@pytest.fixture
def mlflow_server(tmp_path):
    """A real ``mlflow server --serve-artifacts`` on a free loopback port (job runner off), stopped afterwards."""
    port = _free_port()
    artifacts = tmp_path / "server-artifacts"
    log = open(tmp_path / "server.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "mlflow", "server", "--host", "127.0.0.1", "--port", str(port),
                             "--workers", "1", "--backend-store-uri", f"sqlite:///{tmp_path / 'server.db'}",
                             "--serve-artifacts", "--artifacts-destination", str(artifacts)],
                            env={**_env(), "MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false"}, stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True)
    uri = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 120
    while True:
        assert proc.poll() is None, (tmp_path / "server.log").read_text()
        try:
            with urllib.request.urlopen(f"{uri}/health", timeout=2) as response:
                if response.status == 200:
                    break
        except OSError:
            pass
        assert time.monotonic() < deadline, "mlflow server did not answer within 120 s"
        time.sleep(0.5)
    yield uri, artifacts
    os.killpg(proc.pid, signal.SIGTERM)  # the server's own process group (uvicorn worker included)
    proc.wait(timeout=30)
    log.close()


@pytest.mark.slow
def test_with_a_tracking_server_artifacts_go_through_it_and_evaluate_downloads_them(intersection_data, workdir,
                                                                                   starts_csv, mlflow_server):
    uri, artifacts = mlflow_server
    trained = _cli("train", PRESET, "--data", str(intersection_data), "--workdir", str(workdir), "--tracking-uri",
                   uri, "--set", *QUICK)
    assert trained.returncode == 0, trained.stderr
    (run,) = _runs(uri)
    run_id = run.info.run_id
    assert run.info.artifact_uri.startswith("mlflow-artifacts:"), run.info.artifact_uri
    assert list(artifacts.rglob("value_model.pt")) and not (workdir / "mlartifacts").exists()
    assert run.data.tags["nashlab.registered_model"] == "models:/nashlab-intersection-a_a-sl/1"  # the server's registry
    evaluated = _cli("evaluate", "--model", run_id, "--tracking-uri", uri, "--initial-states", str(starts_csv),
                     "--workdir", str(workdir), "--no-figure")
    assert evaluated.returncode == 0, evaluated.stderr
    assert f"logged to run {run_id}" in evaluated.stdout
    logged = MlflowClient(uri).list_artifacts(run_id, "evaluation")
    assert logged and list(artifacts.rglob("summary.json"))  # the evaluation's files are on the server too


def _loads(path: Path) -> bool:
    import torch

    try:
        return "state_dict" in torch.load(path, map_location="cpu", weights_only=False)
    except Exception:  # noqa: BLE001 - a file the kill cut short
        return False


@pytest.mark.slow
@pytest.mark.parametrize("command", ["evaluate", "report"])
def test_evaluate_and_report_fail_within_seconds_on_an_unreachable_server(command, workdir, starts_csv):
    env = {k: v for k, v in _env().items() if not k.startswith("MLFLOW_HTTP_REQUEST")}  # the client's defaults
    uri = f"http://127.0.0.1:{_free_port()}"
    argv = ["--model", "0" * 32, "--initial-states", str(starts_csv)] if command == "evaluate" else []
    # the baseline: starting a process with the libraries the command loads, on this machine now (5-13 s on a
    # loaded 2-core machine); MLflow's own retries would add minutes (7 retries, backoff doubling from 2 s)
    start = time.monotonic()
    subprocess.run([sys.executable, "-c", "import service.cli, mlflow, torch, pandas, scipy"], env=env, cwd=ROOT,
                   check=True, timeout=120)
    startup = time.monotonic() - start
    start = time.monotonic()
    out = _cli(command, *argv, "--workdir", str(workdir), "--tracking-uri", uri, env=env, timeout=120)
    seconds = time.monotonic() - start
    assert out.returncode == 2 and seconds < startup + 10, (seconds, startup, out.stderr)
    assert out.stderr.count("\n") == 1 and out.stderr.startswith(
        f"nashlab {command}: error: --tracking-uri: no MLflow server answers at {uri}"), out.stderr


@pytest.mark.slow
def test_evaluate_and_report_mark_a_killed_trainings_run_failed(intersection_data, workdir, tmp_path, starts_csv):
    long = ["trainer.max_steps=400", "trainer.checkpoint_every_steps=10", "trainer.validate_every_steps=100",
            "trainer.log_every_steps=10", "data.validation_share=0.34", "trainer.cpu_threads=1"]
    with open(tmp_path / "train.log", "w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "service.cli", "train", PRESET, "--data", str(intersection_data),
                                 "--workdir", str(workdir), "--set", *long], env=_env(), cwd=ROOT,
                                stdout=subprocess.DEVNULL, stderr=err)
    deadline = time.monotonic() + 180
    while not list(workdir.glob("checkpoints/*/step-*.ckpt")):
        assert proc.poll() is None, (tmp_path / "train.log").read_text()
        assert time.monotonic() < deadline, "no checkpoint within 180 s"
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    other = tmp_path / "copy"  # the same store twice: one for each command to find the dead run in
    other.mkdir()
    shutil.copy(workdir / "mlflow.db", other / "mlflow.db")
    stores = {"report": workdir, "evaluate": other}
    for store in stores.values():
        (run,) = _runs(f"sqlite:///{store / 'mlflow.db'}")
        assert run.info.status == "RUNNING"
    checkpoint = next(p for p in sorted(workdir.glob("checkpoints/*/*.ckpt")) if _loads(p))  # not one cut by the kill

    report = _cli("report", "--workdir", str(stores["report"]), "--no-figures")
    assert report.returncode == 2 and "has been evaluated" in report.stderr, report.stderr  # nothing to tabulate
    evaluate = _cli("evaluate", "--model", str(checkpoint), "--initial-states", str(starts_csv), "--workdir",
                    str(stores["evaluate"]), "--no-figure")
    assert evaluate.returncode == 0, evaluate.stderr
    for store in stores.values():
        (run,) = _runs(f"sqlite:///{store / 'mlflow.db'}")
        assert run.info.status == "FAILED" and f"owner process {proc.pid}" in run.data.tags[FAILED_REASON]
    fresh = tmp_path / "fresh"  # a work directory without a store: evaluating a file creates none
    assert main(["evaluate", "--model", str(checkpoint), "--initial-states", str(starts_csv), "--workdir", str(fresh),
                 "--no-figure"]) == 0
    assert not (fresh / "mlflow.db").exists()
    for spec in ("0" * 32, "models:/nashlab-intersection-a_a-sl/1"):  # nor does looking for a run there
        assert main(["evaluate", "--model", spec, "--initial-states", str(starts_csv), "--workdir", str(fresh)]) == 2
        assert not (fresh / "mlflow.db").exists()


def test_a_dataset_another_worker_created_at_the_same_moment_is_linked_on_retry(tmp_path):
    """Two workers starting trials on the same data at once: MLflow's log_inputs is look-up-then-insert, so
    one of them can lose the insert with a unique violation (seen with a PostgreSQL-backed server); the
    retry finds the row and only links it to its run. Any other error is raised at once."""
    from mlflow.entities import Dataset, DatasetInput
    from mlflow.exceptions import MlflowException
    from mlflow.tracking import MlflowClient

    from training.tracking import log_once_created

    client = MlflowClient(tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}")
    experiment = client.create_experiment("x")
    winner, loser = (client.create_run(experiment).info.run_id for _ in range(2))
    data = [DatasetInput(Dataset(name="pool", digest="d" * 32, source_type="local", source="{}"), tags=[])]
    client.log_inputs(winner, datasets=data)  # the other worker's insert, a moment earlier
    calls = []

    def racing():
        calls.append(1)
        if len(calls) == 1:  # what the server answered the loser (its look-up ran before the winner's insert)
            raise MlflowException('BAD_REQUEST: (psycopg.errors.UniqueViolation) duplicate key value violates '
                                  'unique constraint "dataset_pk"')
        client.log_inputs(loser, datasets=data)

    log_once_created(racing)
    assert len(calls) == 2
    assert [d.dataset.name for d in client.get_run(loser).inputs.dataset_inputs] == ["pool"]
    other = []

    def failing():
        other.append(1)
        raise MlflowException("RESOURCE_DOES_NOT_EXIST: run gone")

    with pytest.raises(MlflowException, match="RESOURCE_DOES_NOT_EXIST"):
        log_once_created(failing)
    assert len(other) == 1
