"""What the API's monitor starts for a study, read from the stores alone (no ground truth generated here):
``prepare`` until the study records its datasets, nothing while cells wait for workers, ``finish`` once a
cancelled study has nothing running; the states the API shows along the way."""

from __future__ import annotations

from configs.sweep_spec import parse_spec
from configs.workdir import default_tracking_uri
from service.api_jobs import due
from service.api_views import ERROR_ATTR, FINISHED_ATTR, Studies
from sweeps.runner import CANCELLED_ATTR, DATASETS_ATTR, Stores
from sweeps.study import default_storage
from tests.service.conftest import tiny_comparison


def test_the_jobs_a_study_needs_follow_its_recorded_state(tmp_path):
    workdir = tmp_path / "work"
    studies = Studies(Stores(workdir, default_storage(workdir), default_tracking_uri(workdir)))
    detail, created = studies.submit(parse_spec(tiny_comparison()), "comparison")
    assert created and detail["state"] == "preparing"
    assert due(studies, "cmp-tiny") == "prepare"
    study, _ = studies.load("cmp-tiny")

    study.set_user_attr(DATASETS_ATTR, {"data/a,a": "placeholder"})
    assert due(studies, "cmp-tiny") is None  # four cells wait for workers
    assert studies.describe("cmp-tiny")["state"] == "queued"

    studies.cancel("cmp-tiny", "comparison")
    assert studies.describe("cmp-tiny")["state"] == "cancelled"
    assert due(studies, "cmp-tiny") == "finish"  # nothing running: its parent run can be closed
    study.set_user_attr(FINISHED_ATTR, "2026-01-01T00:00:00+00:00")
    assert due(studies, "cmp-tiny") is None

    # a refused preparation is a failed study with its message, and nothing more is started for it
    detail, _ = studies.submit(parse_spec(tiny_comparison("other")), "comparison")
    other, _ = studies.load("other")
    other.set_user_attr(ERROR_ATTR, "budget.steps: 200 steps are too few for intersection/vh-fast")
    assert studies.describe("other")["state"] == "failed"
    assert studies.describe("other")["message"].startswith("budget.steps:")
    assert due(studies, "other") is None
    assert not other.user_attrs.get(CANCELLED_ATTR)
