"""A cancelled study hands out no further trial: ``sweeps.worker.work`` reads ``cancelled`` before each one.

A real journal store with a comparison's cells enqueued. The study records placeholder datasets and parent
run (what ``work`` checks for), so that a trial that does start fails at once instead of training: the
uncancelled control shows that ``work`` would otherwise have taken a cell.
"""

from __future__ import annotations

from configs.sweep_spec import parse_spec
from sweeps import study as st
from sweeps.parent import PARENT_ATTR
from sweeps.runner import CANCELLED_ATTR, DATASETS_ATTR, Stores
from sweeps.worker import WorkerOptions, work
from tests.service.conftest import tiny_comparison


def _launched(tmp_path, name: str):
    workdir = tmp_path / "work"
    stores = Stores(workdir, st.default_storage(workdir), f"sqlite:///{workdir / 'mlflow.db'}")
    spec = parse_spec(tiny_comparison(name))
    study = st.open_study(spec, st.open_storage(stores.storage_url))
    study.set_user_attr(DATASETS_ATTR, {})
    study.set_user_attr(PARENT_ATTR, "placeholder")
    assert st.enqueue_cells(study, spec.cells()) == 4
    return stores, study


def test_a_worker_takes_no_trial_of_a_cancelled_study(tmp_path):
    stores, study = _launched(tmp_path, "cancelled")
    study.set_user_attr(CANCELLED_ATTR, "2026-01-01T00:00:00+00:00")
    assert work(stores, "cancelled") == 0
    assert st.counts(study) == {"waiting": 4, "running": 0, "complete": 0, "pruned": 0, "failed": 0}


def test_the_same_worker_takes_a_trial_of_a_study_that_is_not_cancelled(tmp_path):
    stores, study = _launched(tmp_path, "going")
    assert work(stores, "going", WorkerOptions(max_trials=1)) == 1
    counts = st.counts(study)
    # taken, failed (placeholder data) and enqueued again with the same cell: a retry
    assert counts == {"waiting": 4, "running": 0, "complete": 0, "pruned": 0, "failed": 1}
    failed = study.get_trials(states=(st.TrialState.FAIL,))[0]
    retry = [t for t in study.get_trials(states=(st.TrialState.WAITING,)) if t.user_attrs.get("retry_of") == 0]
    assert len(retry) == 1 and retry[0].user_attrs["cell"] == failed.user_attrs["cell"]
    assert retry[0].user_attrs["attempt"] == 2 and "KeyError" in failed.user_attrs["failure"]
