"""Signals, kills and resume, with real ``nashlab train`` processes and a real MLflow store: SIGTERM exits 143
with a checkpoint that resumes the same run exactly; a ``kill -9`` run is reaped FAILED and resumes in the same
run; a bad ``--resume`` is refused before anything exists; an unreachable tracking server fails in seconds;
a wall-clock cap that cuts the schedule short says so."""

from __future__ import annotations

import logging
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from mlflow import MlflowClient

from configs import load_config
from configs.tracking_store import FAILED_REASON, OWNER_PID, OWNER_START, owner_tags, reap_dead_runs
from configs.workdir import initialise_tracking_store
from service.cli import main
from training.fit import fit

ROOT = Path(__file__).resolve().parents[2]
PRESET = "intersection/sl-reference"
#: 400 cheap steps (a few seconds) with a checkpoint every 10, so a signal lands mid-run
QUICK = ["trainer.max_steps=400", "trainer.checkpoint_every_steps=10", "trainer.validate_every_steps=100",
         "trainer.log_every_steps=10", "data.validation_share=0.34", "trainer.cpu_threads=1"]


def _env() -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("MLFLOW_TRACKING_URI", None)
    return env


def _argv(data, workdir, *extra) -> list[str]:
    return [sys.executable, "-m", "service.cli", "train", PRESET, "--data", str(data), "--workdir", str(workdir),
            "--set", *QUICK, *extra]


def _start_and_wait_for_a_checkpoint(argv, workdir: Path, log: Path) -> subprocess.Popen:
    with open(log, "w") as err:
        proc = subprocess.Popen(argv, env=_env(), stdout=subprocess.DEVNULL, stderr=err, cwd=ROOT)
    deadline = time.monotonic() + 180
    while not list(workdir.glob("checkpoints/*/step-*.ckpt")):
        assert proc.poll() is None, log.read_text()
        assert time.monotonic() < deadline, "no checkpoint within 180 s"
        time.sleep(0.05)
    return proc


def _client(workdir) -> MlflowClient:
    return MlflowClient(f"sqlite:///{workdir / 'mlflow.db'}")


def _only_run(workdir):
    client = _client(workdir)
    runs = client.search_runs([e.experiment_id for e in client.search_experiments()])
    assert len(runs) == 1, [r.info.run_id for r in runs]
    return runs[0]


def _states(workdir) -> list:
    """Every run's id, status, end time and tags: what a refused or idle command must leave as it was."""
    client = _client(workdir)
    runs = client.search_runs([e.experiment_id for e in client.search_experiments()])
    return sorted((r.info.run_id, r.info.status, r.info.end_time, sorted(r.data.tags.items())) for r in runs)


def _run_id_printed(stdout: str) -> str:
    return re.findall(r"^mlflow_run_id=(\S+)$", stdout, flags=re.M)[-1]


def _assert_metrics_continue(workdir, run_id: str) -> None:
    """Every 10th step logged exactly once, up to the end: the resumed half continued the same history."""
    steps = [m.step for m in _client(workdir).get_metric_history(run_id, "train/loss")]
    assert sorted(steps) == sorted(set(steps)) and len(steps) == 40 and max(steps) >= 390, steps


def _interrupt(signum, data, workdir: Path, log: Path):
    """Start a training, signal it once it has trained some steps; its exit code, step and checkpoint."""
    proc = _start_and_wait_for_a_checkpoint(_argv(data, workdir), workdir, log)
    proc.send_signal(signum)
    code = proc.wait(timeout=120)
    last = log.read_text().strip().splitlines()[-1]
    match = re.fullmatch(rf"nashlab train: interrupted by {signum.name} at step (\d+); resume with the same "
                         r"arguments plus --resume (\S+)", last)
    assert match, last
    step, checkpoint = int(match[1]), Path(match[2])
    assert checkpoint.name == "last.ckpt" and 0 < step < 400
    assert torch.load(checkpoint, weights_only=False)["global_step"] == step
    killed = _only_run(workdir)
    assert killed.info.status == "KILLED" and str(checkpoint) in killed.data.tags["nashlab.interrupted"]
    return code, step, checkpoint, killed


@pytest.mark.slow
def test_ctrl_c_exits_130_naming_its_checkpoint(intersection_data, workdir, tmp_path):
    code, *_ = _interrupt(signal.SIGINT, intersection_data, workdir, tmp_path / "err")
    assert code == 130


@pytest.mark.slow
def test_sigterm_exits_143_naming_a_checkpoint_that_resumes_the_same_run_exactly(intersection_data, workdir,
                                                                              tmp_path):
    code, step, checkpoint, killed = _interrupt(signal.SIGTERM, intersection_data, workdir, tmp_path / "err")
    assert code == 143

    resumed = subprocess.run(_argv(intersection_data, workdir, "--resume", str(checkpoint)), env=_env(), cwd=ROOT,
                             capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    run = _only_run(workdir)  # no second run: the same one, finished
    assert _run_id_printed(resumed.stdout) == run.info.run_id == killed.info.run_id
    assert run.info.status == "FINISHED" and run.data.tags["nashlab.resumed"].startswith(f"step {step} ")
    assert "nashlab.interrupted" not in run.data.tags
    _assert_metrics_continue(workdir, run.info.run_id)

    config = load_config(PRESET, QUICK + [f"data.dataset={intersection_data}"])
    whole = fit(config, workdir=tmp_path / "whole", tracking=None, progress=False)
    got = torch.load(workdir / "checkpoints" / run.info.run_id / "final.ckpt", weights_only=False)["state_dict"]
    expected = torch.load(whole.checkpoint, weights_only=False)["state_dict"]
    assert all(torch.equal(value, got[name]) for name, value in expected.items())


@pytest.mark.slow
def test_a_killed_run_is_reaped_failed_and_resume_continues_it(intersection_data, workdir, tmp_path):
    proc = _start_and_wait_for_a_checkpoint(_argv(intersection_data, workdir), workdir, tmp_path / "err")
    proc.kill()  # kill -9: nothing runs in the process any more
    assert proc.wait(timeout=60) == -signal.SIGKILL
    run = _only_run(workdir)
    assert run.info.status == "RUNNING" and run.data.tags[OWNER_PID] == str(proc.pid)

    client = _client(workdir)
    alive = client.create_run(run.info.experiment_id, tags=owner_tags()).info.run_id  # this test's own process
    reused = client.create_run(run.info.experiment_id, tags={**owner_tags(), OWNER_START: "1"}).info.run_id
    reaped = reap_dead_runs(f"sqlite:///{workdir / 'mlflow.db'}")
    assert sorted(reaped) == sorted([run.info.run_id, reused])
    dead = client.get_run(run.info.run_id)
    assert dead.info.status == "FAILED" and f"owner process {proc.pid}" in dead.data.tags[FAILED_REASON]
    assert "another process" in client.get_run(reused).data.tags[FAILED_REASON]
    assert client.get_run(alive).info.status == "RUNNING"
    client.delete_run(alive)
    client.delete_run(reused)

    checkpoint = max(workdir.glob("checkpoints/*/step-*.ckpt"), key=lambda p: p.stat().st_mtime)
    resumed = subprocess.run(_argv(intersection_data, workdir, "--resume", str(checkpoint)), env=_env(), cwd=ROOT,
                             capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert _run_id_printed(resumed.stdout) == run.info.run_id
    after = client.get_run(run.info.run_id)
    assert after.info.status == "FINISHED" and FAILED_REASON not in after.data.tags
    assert after.data.tags[OWNER_PID] != str(proc.pid)


def test_reaper_runs_when_train_opens_the_store(intersection_data, workdir, tmp_path):
    """A dead owner's RUNNING run is found by the next ``nashlab train`` (here a tiny toy run)."""
    initialise_tracking_store(f"sqlite:///{workdir / 'mlflow.db'}")
    client = _client(workdir)
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    experiment = client.create_experiment("elsewhere")
    orphan = client.create_run(experiment, tags=owner_tags(gone.pid)).info.run_id
    assert main(["train", "toy/sl", "--workdir", str(workdir), "--set", "trainer.max_steps=2"]) == 0
    assert client.get_run(orphan).info.status == "FAILED"


TOY = ["trainer.max_steps=20", "trainer.checkpoint_every_steps=5"]


def _toy_run(work, **kwargs):
    return fit(load_config("toy/sl", TOY), workdir=work, progress=False, **kwargs)


@pytest.fixture
def toy_mid_run(workdir):
    """A tracked toy/sl run (20 steps) stopped at step 10: its work directory and checkpoint."""
    result = _toy_run(workdir, stop_after_steps=10)
    assert result.stopped_early == "stop_after_steps at step 10 of 20"
    return workdir, result.checkpoint


def test_a_cut_the_caller_asked_for_is_said_in_the_result_not_logged_as_news(tmp_path, caplog):
    """A step-rate calibration stops each of its probe runs after a few steps: no INFO line per probe telling the
    user to --resume a throwaway checkpoint; a wall-clock cap that cuts a schedule still warns (below)."""
    with caplog.at_level(logging.INFO, logger="training.fit"):
        result = fit(load_config("toy/sl", TOY), workdir=tmp_path, tracking=None, progress=False, stop_after_steps=4)
    assert result.stopped_early == "stop_after_steps at step 4 of 20"
    said = [r.getMessage() for r in caplog.records if r.name == "training.fit" and r.levelno >= logging.INFO]
    assert said == ["trained toy/sl for 4 steps"], said


@pytest.fixture(scope="module")
def toy_finished(tmp_path_factory):
    work = tmp_path_factory.mktemp("toy-finished")
    return work, _toy_run(work).checkpoint


@pytest.mark.parametrize("argv, words", [
    (["toy/hl"], ["method.name", "supervised", "hybrid"]),  # another preset
    (["toy/sl", "--set", *TOY, "optimiser.learning_rate=0.1"], ["optimiser.learning_rate"]),
    (["toy/sl", "--set", *TOY, "trainer.seed=3"], ["trainer.seed"]),
])
def test_resume_with_another_config_is_refused_naming_the_fields(argv, words, toy_mid_run, capsys):
    work, mid_run = toy_mid_run
    before = _states(work)
    assert main(["train", *argv, "--workdir", str(work), "--resume", str(mid_run)]) == 2
    message = capsys.readouterr().err
    assert message.count("\n") == 1 and message.startswith("nashlab train: error: --resume: ")
    assert all(w in message for w in words), message
    assert _states(work) == before  # nothing changed in the store


def test_not_a_checkpoint_is_refused_before_anything_exists(workdir, tmp_path, capsys):
    junk = tmp_path / "junk.ckpt"
    junk.write_text("not a checkpoint")
    plain = tmp_path / "plain.pt"
    torch.save({"weights": torch.zeros(2)}, plain)
    for path in (junk, plain):
        assert main(["train", "toy/sl", "--workdir", str(workdir), "--resume", str(path)]) == 2
        message = capsys.readouterr().err
        assert message.count("\n") == 1 and message.startswith(f"nashlab train: error: --resume: {path} is not a")
    assert not (workdir / "mlflow.db").exists() and not (workdir / "checkpoints").exists()


def test_resuming_a_finished_run_does_nothing(toy_finished, capsys):
    work, final = toy_finished
    before = _states(work)
    files = sorted(p.stat().st_mtime_ns for p in final.parent.iterdir())
    assert main(["train", "toy/sl", "--set", *TOY, "--workdir", str(work), "--resume", str(final)]) == 0
    captured = capsys.readouterr()
    assert "already reached step 20 of 20" in captured.err and "nothing to do" in captured.err
    assert "mlflow_run_id" not in captured.out
    assert _states(work) == before
    assert sorted(p.stat().st_mtime_ns for p in final.parent.iterdir()) == files


def test_resume_may_change_the_logging_cadence_and_continues_the_same_run(toy_mid_run, capsys):
    work, mid_run = toy_mid_run
    run_id = _only_run(work).info.run_id
    assert main(["train", "toy/sl", "--workdir", str(work), "--resume", str(mid_run), "--set", *TOY,
                 "trainer.log_every_steps=10", "trainer.validate_every_steps=7", "--max-time", "10m"]) == 0
    assert _run_id_printed(capsys.readouterr().out) == run_id
    run = _only_run(work)
    assert run.info.run_id == run_id and run.info.status == "FINISHED" and "nashlab.stopped_early" not in run.data.tags
    assert torch.load(work / "checkpoints" / run_id / "final.ckpt", weights_only=False)["global_step"] == 20


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_tracking_server_fails_within_seconds(workdir):
    env = {k: v for k, v in _env().items() if not k.startswith("MLFLOW_HTTP_REQUEST")}  # the client's defaults
    uri = f"http://127.0.0.1:{_closed_port()}"
    start = time.monotonic()
    out = subprocess.run([sys.executable, "-m", "service.cli", "train", "toy/sl", "--workdir", str(workdir),
                          "--tracking-uri", uri], env=env, cwd=ROOT, capture_output=True, text=True, timeout=120)
    seconds = time.monotonic() - start
    assert out.returncode == 2 and seconds < 10, (seconds, out.stderr)
    assert out.stderr.count("\n") == 1 and out.stderr.startswith(f"nashlab train: error: --tracking-uri: no MLflow "
                                                                  f"server answers at {uri}"), out.stderr
    assert not list(workdir.iterdir())  # nothing trained, nothing written


@pytest.mark.parametrize("below", ["", "sub"])
def test_unwritable_workdir_is_one_line_naming_it(below, tmp_path, capsys):
    (tmp_path / "a-file").write_text("x")  # a file where the directory should be (root can write anywhere else)
    path = tmp_path / "a-file" / below if below else tmp_path / "a-file"
    assert main(["train", "toy/sl", "--workdir", str(path)]) == 2
    message = capsys.readouterr().err
    assert message.count("\n") == 1 and message.startswith(f"nashlab train: error: --workdir: {path} is not a "
                                                           "writable directory"), message


def test_a_wall_clock_cap_that_cuts_the_schedule_says_so(intersection_data, workdir, capsys):
    assert main(["train", PRESET, "--data", str(intersection_data), "--workdir", str(workdir), "--max-time", "2s",
                 "--set", "data.validation_share=0.34", "trainer.cpu_threads=1"]) == 0
    err = capsys.readouterr().err
    match = re.search(r"warning: stopped early: max_time at step (\d+) of 100000; the schedule did not finish", err)
    assert match, err
    assert _only_run(workdir).data.tags["nashlab.stopped_early"] == f"max_time at step {match[1]} of 100000"



def test_resume_in_another_store_is_refused_naming_where_the_run_is(toy_mid_run, tmp_path, capsys):
    work, mid_run = toy_mid_run
    other = tmp_path / "other"
    assert main(["train", "toy/sl", "--set", *TOY, "--workdir", str(other), "--resume", str(mid_run)]) == 2
    message = capsys.readouterr().err
    assert message.count("\n") == 1 and message.startswith("nashlab train: error: --resume: ")
    assert f"--tracking-uri sqlite:///{work / 'mlflow.db'}" in message, message
    assert not (other / "mlflow.db").exists()  # no store was created there
