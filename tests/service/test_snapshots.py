"""How the API reads a study (``service.api_views``): one read shared by concurrent requests for at most
``max_age`` seconds, read again at once after this process writes, and the best value and Pareto front
derived from that read the way Optuna derives them from the storage.

Real journal stores in a temporary work directory; the studies are written with Optuna directly (what a
worker or another API process does), then read through :class:`Studies`.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import optuna
from optuna.trial import TrialState, create_trial

from configs.sweep_spec import parse_spec
from configs.tracking_store import owner_tags
from configs.workdir import default_tracking_uri
from service.api_jobs import Monitor
from service.api_views import SUBMITTED_ATTR, Studies
from sweeps import study as st
from sweeps.runner import CANCELLED_ATTR, DATASETS_ATTR, Stores
from tests.service.conftest import tiny_comparison, tiny_sweep


def _stores(tmp_path) -> Stores:
    workdir = tmp_path / "work"
    return Stores(workdir, st.default_storage(workdir), default_tracking_uri(workdir))


def _queued_comparison(stores: Stores, name: str = "cmp-tiny") -> optuna.Study:
    spec = parse_spec(tiny_comparison(name))
    study = st.open_study(spec, st.open_storage(stores.storage_url))
    study.set_user_attr(SUBMITTED_ATTR, "2026-01-01T00:00:00+00:00")
    study.set_user_attr(DATASETS_ATTR, {"data/a,a": "placeholder"})
    st.enqueue_cells(study, spec.cells())
    return study


def test_concurrent_requests_share_one_read_and_writes_here_are_read_at_once(tmp_path):
    stores = _stores(tmp_path)
    study = _queued_comparison(stores)
    studies = Studies(stores, max_age=60)

    barrier = threading.Barrier(8)
    answers = []

    def request():
        barrier.wait()
        answers.append(studies.describe("cmp-tiny", "comparison"))

    threads = [threading.Thread(target=request) for _ in range(8)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert studies.snapshots.reads == 1  # eight requests at once, one read of the storage
    assert [a["state"] for a in answers] == ["queued"] * 8 and answers[0]["trials"]["waiting"] == 4
    assert studies.names("comparison") == ["cmp-tiny"] and studies.snapshots.reads == 2

    # another process's write shows once the read is older than max_age (here: only when asked fresh) ...
    study.set_user_attr(CANCELLED_ATTR, "2026-01-01T00:00:01+00:00")
    assert studies.describe("cmp-tiny")["state"] == "queued"
    assert studies.describe("cmp-tiny", fresh=True)["state"] == "cancelled"
    # ... and this process's own writes at once
    _queued_comparison(stores, "other")
    assert studies.describe("other")["state"] == "queued"
    assert studies.cancel("other", "comparison")["state"] == "cancelled"
    assert studies.describe("other")["state"] == "cancelled"


def test_a_read_older_than_max_age_is_not_answered(tmp_path):
    stores = _stores(tmp_path)
    study = _queued_comparison(stores)
    studies = Studies(stores, max_age=0.2)
    assert studies.describe("cmp-tiny")["trials"]["running"] == 0
    trial = study.ask()  # a worker takes a cell
    assert studies.describe("cmp-tiny")["trials"]["running"] == 0  # the same read, less than 0.2 s old
    time.sleep(0.25)
    assert studies.describe("cmp-tiny")["trials"]["running"] == 1
    assert studies.describe("cmp-tiny")["state"] == "running"
    study.tell(trial, 1.0)

    uncached = Studies(stores)  # max_age 0: every call reads
    for _ in range(3):
        uncached.describe("cmp-tiny")
    assert uncached.snapshots.reads == 3


def test_the_monitor_reaps_from_its_read_and_the_next_answers_show_the_cell_put_back(tmp_path):
    stores = _stores(tmp_path)
    study = _queued_comparison(stores)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    owner = owner_tags(dead.pid)
    dead.wait()
    study.ask().set_user_attr("owner", owner)  # a worker took a cell and died
    studies = Studies(stores, max_age=60)
    assert studies.describe("cmp-tiny")["trials"]["running"] == 1

    Monitor(studies, interval=1).look_after("cmp-tiny")  # one tick's work for the study, in this thread
    assert studies.describe("cmp-tiny")["trials"] == {"waiting": 4, "running": 0, "complete": 0, "pruned": 0,
                                                      "failed": 1}
    assert st.counts(study) == studies.describe("cmp-tiny")["trials"]  # what the storage holds


def test_best_value_and_pareto_front_are_optunas(tmp_path):
    stores = _stores(tmp_path)
    storage = st.open_storage(stores.storage_url)
    studies = Studies(stores)

    one = st.open_study(parse_spec(tiny_sweep("one", objectives=[{"metric": "value_mae",
                                                                     "direction": "maximize"}])), storage)
    assert studies.describe("one")["best_value"] is None  # nothing complete yet
    for value in (0.5, 2.0, 1.0, 2.0):
        one.add_trial(create_trial(value=value))
    one.add_trial(create_trial(state=TrialState.FAIL))
    got = studies.describe("one", "sweep")
    assert (got["best_value"], got["best_trial"]) == (one.best_value, one.best_trial.number) == (2.0, 1)
    assert got["pareto_trials"] is None

    two = st.open_study(parse_spec(tiny_sweep("two", objectives=[
        {"metric": "value_mae"}, {"metric": "control_mae", "direction": "maximize"}])), storage)
    for v in [(1, 5), (2, 8), (5, 9), (3, 7), (2, 8), (6, 9), (1, 4)]:
        two.add_trial(create_trial(values=list(v)))
    two.add_trial(create_trial(state=TrialState.PRUNED))
    got = studies.describe("two", "sweep")
    # (3, 7) is dominated by (2, 8), (6, 9) by (5, 9), (1, 4) by (1, 5); the twin (2, 8)s both stay
    assert got["pareto_trials"] == len(two.best_trials) == 4
    assert got["best_value"] is None and got["best_trial"] is None
