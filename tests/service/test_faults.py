"""Faults with real processes: workers killed, PostgreSQL restarted, workers racing on a new database, the
MLflow server gone. Each test launches a small comparison in-process (``launch(..., workers=0)``: data,
parent run, cells) and runs ``nashlab worker`` processes against it, then checks what the stores say.
"""

from __future__ import annotations

import signal
import subprocess
import time

import optuna
import pytest
from optuna.trial import TrialState

from sweeps import study as st
from sweeps.runner import Stores, launch
from tests.service.conftest import ROOT, MlflowServer, worker_command, worker_env
from tests.sweeps.conftest import shrink


def _spec(name: str, methods=("SL", "SSL"), seeds=(0,), steps: int = 60):
    raw = shrink("compare-default", seeds=list(seeds), steps=steps).model_dump(mode="json")
    raw["methods"] = [m for m in raw["methods"] if m["label"] in methods]
    raw["name"] = name
    from configs.sweep_spec import parse_spec

    return parse_spec(raw)


def _launch(spec, stores: Stores) -> optuna.Study:
    _summary, done, _files = launch(spec, stores, workers=0)
    assert not done
    return optuna.load_study(study_name=spec.name, storage=st.open_storage(stores.storage_url))


def _worker(stores: Stores, study: str, log, *extra: str) -> subprocess.Popen:
    cmd = worker_command(stores.storage_url, study, stores.tracking_uri, stores.workdir, 1, "--poll-seconds", "1",
                         "--grace-period", str(stores.grace_period), *extra)
    return subprocess.Popen(cmd, cwd=ROOT, env=worker_env(), stdout=open(log, "w"), stderr=subprocess.STDOUT)


def _wait_for(what, timeout: float, every: float = 0.2):
    deadline = time.time() + timeout
    while time.time() < deadline:
        found = what()
        if found:
            return found
        time.sleep(every)
    raise AssertionError(f"not seen within {timeout} s")


def _training(study: optuna.Study, pid: int | None = None):
    """A RUNNING trial whose MLflow run has started (training under way), of worker ``pid`` if given."""
    for trial in study.get_trials(states=(TrialState.RUNNING,)):
        owner = trial.user_attrs.get("owner", {})
        if trial.user_attrs.get("mlflow_run_id") and (pid is None or owner.get("nashlab.owner.pid") == str(pid)):
            return trial
    return None


def _one_complete_per_cell(study: optuna.Study, spec) -> dict[str, optuna.trial.FrozenTrial]:
    trials = study.get_trials()
    assert not [t.number for t in trials if t.state in (TrialState.RUNNING, TrialState.WAITING)]
    complete = {}
    for trial in trials:
        if trial.state == TrialState.COMPLETE:
            assert trial.user_attrs["slot"] not in complete, f"cell {trial.user_attrs['slot']} ran twice"
            complete[trial.user_attrs["slot"]] = trial
    assert sorted(complete) == sorted(c["slot"] for c in spec.cells())
    return complete


def _finish(procs, logs, timeout: float = 600) -> None:
    try:
        for proc, log in zip(procs, logs):
            assert proc.wait(timeout=timeout) == 0, log.read_text()[-4000:]
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()


@pytest.mark.slow
def test_a_worker_killed_mid_trial_has_its_cell_retried_by_the_other(databases, mlflow_server, tmp_path):
    from mlflow.tracking import MlflowClient

    stores = Stores(tmp_path / "work", databases[0], mlflow_server)
    spec = _spec("kill9", steps=400)
    study = _launch(spec, stores)
    logs = [tmp_path / "a.log", tmp_path / "b.log"]
    a = _worker(stores, spec.name, logs[0])
    victim = _wait_for(lambda: _training(study, a.pid), timeout=300)
    b = _worker(stores, spec.name, logs[1])
    a.send_signal(signal.SIGKILL)  # mid-trial: its MLflow run is open, its trial RUNNING
    a.wait(timeout=30)
    _finish([b], [logs[1]])

    complete = _one_complete_per_cell(study, spec)
    dead = study.get_trials()[victim.number]
    assert dead.state == TrialState.FAIL and "died" in dead.user_attrs["failure"]
    retried = complete[victim.user_attrs["slot"]]
    assert retried.user_attrs["retry_of"] == victim.number and retried.user_attrs["cell"] == victim.user_attrs["cell"]
    assert str(b.pid) == retried.user_attrs["owner"]["nashlab.owner.pid"]  # the other worker ran it
    client = MlflowClient(tracking_uri=mlflow_server)
    gone = client.get_run(victim.user_attrs["mlflow_run_id"])
    assert gone.info.status == "FAILED" and "died" in gone.data.tags["nashlab.failed_reason"]
    assert {client.get_run(t.user_attrs["mlflow_run_id"]).info.status for t in complete.values()} == {"FINISHED"}


@pytest.mark.slow
def test_workers_ride_out_a_postgres_restart_mid_trial(throwaway_postgres, mlflow_server, tmp_path):
    stores = Stores(tmp_path / "work", throwaway_postgres.url, mlflow_server, grace_period=20)
    spec = _spec("pg-restart", steps=400)
    study = _launch(spec, stores)
    logs = [tmp_path / "a.log", tmp_path / "b.log"]
    procs = [_worker(stores, spec.name, log) for log in logs]
    _wait_for(lambda: _training(study), timeout=300)
    throwaway_postgres.stop()  # every connection cut; the heartbeat (every 5 s) and the polls fail meanwhile
    time.sleep(8)
    throwaway_postgres.start()
    _finish(procs, logs)

    study = optuna.load_study(study_name=spec.name, storage=st.open_storage(stores.storage_url))
    _one_complete_per_cell(study, spec)
    assert not study.get_trials(states=(TrialState.FAIL,))  # the outage was shorter than the grace period
    output = "\n".join(log.read_text() for log in logs)
    assert "storage error" in output or "storage unreachable" in output or "heartbeat of trial" in output, output
    # the driver's own words are logged, not just "an error occurred"
    assert any(s in output for s in ("Connection refused", "terminating connection", "server closed the connection",
                                     "connection failed", "consuming input failed")), output[-4000:]


@pytest.mark.slow
def test_four_workers_cold_start_on_a_new_database(databases, mlflow_server, tmp_path):
    from mlflow.tracking import MlflowClient

    stores = Stores(tmp_path / "work", databases[0], mlflow_server)
    spec = _spec("cold", seeds=(0, 1))  # 4 cells
    logs = [tmp_path / f"w{i}.log" for i in range(4)]
    # all four at once on a database with no schema yet, waiting for a study that does not exist yet
    procs = [_worker(stores, spec.name, log, "--wait") for log in logs]
    time.sleep(3)
    study = _launch(spec, stores)
    _finish(procs, logs)

    assert len(study.get_trials()) == 4  # nothing duplicated: one trial per cell, no retries needed
    complete = _one_complete_per_cell(study, spec)
    for log in logs:
        assert "Traceback" not in log.read_text(), log.read_text()[-4000:]
    runs = [MlflowClient(tracking_uri=mlflow_server).get_run(t.user_attrs["mlflow_run_id"]) for t in complete.values()]
    assert [r.info.status for r in runs] == ["FINISHED"] * 4


@pytest.mark.slow
def test_a_worker_fails_fast_when_the_mlflow_server_is_gone(databases, tmp_path):
    (tmp_path / "srv").mkdir()
    server = MlflowServer(databases[1], tmp_path / "srv").start()
    try:
        stores = Stores(tmp_path / "work", databases[0], server.uri)
        spec = _spec("no-mlflow", steps=400)
        study = _launch(spec, stores)
        log = tmp_path / "w.log"
        proc = _worker(stores, spec.name, log)
        victim = _wait_for(lambda: _training(study, proc.pid), timeout=300)
        server.kill()
        started = time.time()
        rc = proc.wait(timeout=180)  # not hanging on retries
        assert rc == 2 and time.time() - started < 150, log.read_text()[-4000:]
        assert f"--tracking-uri: no MLflow server answers at {server.uri}" in log.read_text()
        trial = study.get_trials()[victim.number]
        assert trial.state == TrialState.FAIL  # told, not left RUNNING
        waiting = study.get_trials(states=(TrialState.WAITING,))
        assert sorted(str(t.user_attrs.get("retry_of")) for t in waiting) == sorted(
            [str(victim.number)] + ["None"] * (len(spec.cells()) - 1))  # the failed cell is back, with the other

        # and the worker does not even start against a server that is not there
        started = time.time()
        again = _worker(stores, spec.name, tmp_path / "w2.log")
        assert again.wait(timeout=60) == 2 and time.time() - started < 30
        assert "--tracking-uri: no MLflow server answers" in (tmp_path / "w2.log").read_text()

        # the server back: a worker finishes the comparison; nothing of it was lost
        server.start()
        _finish([_worker(stores, spec.name, tmp_path / "w3.log")], [tmp_path / "w3.log"])
        _one_complete_per_cell(study, spec)
    finally:
        server.kill()


@pytest.mark.slow
def test_a_silent_worker_is_failed_by_its_heartbeat_and_its_trial_retried(databases, mlflow_server, tmp_path):
    """A worker that stops beating (``SIGSTOP``: alive, so no owner check can tell, as on another machine) has
    its trial failed after the grace period and retried by the other; woken, it drops its stale result."""
    stores = Stores(tmp_path / "work", databases[0], mlflow_server, grace_period=10)
    spec = _spec("silent", steps=400)
    study = _launch(spec, stores)
    logs = [tmp_path / "a.log", tmp_path / "b.log"]
    a = _worker(stores, spec.name, logs[0])
    victim = _wait_for(lambda: _training(study, a.pid), timeout=300)
    a.send_signal(signal.SIGSTOP)
    try:
        b = _worker(stores, spec.name, logs[1])
        failed = _wait_for(lambda: [t for t in study.get_trials(states=(TrialState.FAIL,))], timeout=120, every=1)
        assert [t.number for t in failed] == [victim.number]
        assert "no heartbeat" in failed[0].user_attrs["failure"] and str(a.pid) in failed[0].user_attrs["failure"]
    finally:
        a.send_signal(signal.SIGCONT)
    _finish([a, b], logs)

    complete = _one_complete_per_cell(study, spec)
    assert complete[victim.user_attrs["slot"]].user_attrs["retry_of"] == victim.number
    assert f"trial {victim.number} was failed meanwhile" in logs[0].read_text()
