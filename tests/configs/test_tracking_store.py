"""Who owns a run, and whether that process is still alive: real processes, no mocks.

The owner check reads the process table through psutil (the same calls on Linux and macOS): a process that
has exited (reaped, or a zombie its parent has not waited for yet) is dead, a running one is alive, and a
pid now held by a later process is not mistaken for its owner.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time

import pytest

from configs import tracking_store as ts
from configs.tracking_store import OWNER_HOST, OWNER_PID, OWNER_START, owner_dead, owner_tags


@pytest.fixture
def sleeper():
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    yield proc
    proc.kill()
    proc.wait()


def _exited() -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc


def test_a_live_owner_is_alive(sleeper):
    tags = owner_tags(sleeper.pid)
    assert tags[OWNER_PID] == str(sleeper.pid) and tags[OWNER_HOST] == socket.gethostname()
    assert float(tags[OWNER_START]) == pytest.approx(time.time(), abs=60)  # seconds since the epoch
    assert owner_dead(tags) is None
    assert owner_dead(owner_tags()) is None  # this test's own process


def test_an_owner_that_exited_is_dead():
    tags = owner_tags(_exited().pid)
    assert tags[OWNER_START] == ""  # nothing to record of a process that is gone
    assert owner_dead(tags) == f"owner process {tags[OWNER_PID]} on {socket.gethostname()} died (no such process)"


def test_an_owner_killed_but_not_yet_reaped_is_dead(sleeper):
    tags = owner_tags(sleeper.pid)
    sleeper.kill()
    deadline = time.time() + 30
    while owner_dead(tags) is None and time.time() < deadline:  # a zombie until its parent (this test) waits
        time.sleep(0.05)
    assert "no such process" in owner_dead(tags)
    assert sleeper.returncode is None  # not waited for: it was judged a zombie


def test_a_pid_held_by_a_later_process_is_not_its_owner(sleeper):
    tags = owner_tags(sleeper.pid)
    earlier = float(tags[OWNER_START]) - 10 * ts.REUSE_MARGIN_S  # the owner started earlier: this is another process
    assert "now belongs to another process" in owner_dead({**tags, OWNER_START: f"{earlier:.2f}"})
    # within the margin (rounding, a small clock correction), or a clock set back: still the owner
    assert owner_dead({**tags, OWNER_START: f"{float(tags[OWNER_START]) - ts.REUSE_MARGIN_S / 2:.2f}"}) is None
    assert owner_dead({**tags, OWNER_START: f"{float(tags[OWNER_START]) + 3600:.2f}"}) is None


def test_owners_that_cannot_be_checked_from_here_are_left_alone():
    gone = owner_tags(_exited().pid)
    assert owner_dead({**gone, OWNER_HOST: "another-host"}) is None
    assert owner_dead({}) is None
    # a run recorded before the creation time was (pid and clock ticks): judged by its pid alone
    legacy = {OWNER_HOST: socket.gethostname(), OWNER_PID: gone[OWNER_PID], "nashlab.owner.start_ticks": "123"}
    assert "no such process" in owner_dead(legacy)
    assert owner_dead({**legacy, OWNER_PID: str(os.getpid())}) is None


def test_reaping_fails_the_dead_owners_running_run_only(tmp_path, sleeper):
    from mlflow.tracking import MlflowClient

    from configs.workdir import initialise_tracking_store

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    initialise_tracking_store(uri)
    client = MlflowClient(tracking_uri=uri)
    experiment = client.create_experiment("owners")
    dead = client.create_run(experiment, tags=owner_tags(_exited().pid)).info.run_id
    alive = client.create_run(experiment, tags=owner_tags(sleeper.pid)).info.run_id
    assert ts.reap_dead_runs(uri) == [dead]
    assert client.get_run(dead).info.status == "FAILED"
    assert "no such process" in client.get_run(dead).data.tags[ts.FAILED_REASON]
    assert client.get_run(alive).info.status == "RUNNING"
