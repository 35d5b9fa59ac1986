"""The comparison/sweep ETA: cells that run side by side are not counted as if run one after another, and
each waiting cell costs what its own method's finished cells cost (a real Optuna study, trials with known times)."""

from __future__ import annotations

from datetime import datetime, timedelta

import optuna
import pytest
from optuna.distributions import FloatDistribution
from optuna.trial import FrozenTrial, TrialState

from configs.sweep_spec import load_spec, parse_spec
from sweeps.runner import eta_seconds, progress

T0 = datetime(2026, 12, 22, 8, 0, 0)


def _comparison(methods=("SL", "SSL"), seeds=(0, 1)):
    """paper-table4 cut to ``methods`` (SL: 120 000 steps, SSL: 12 000) on ``seeds``."""
    raw = load_spec("paper-table4").model_dump(mode="json")
    raw["methods"] = [m for m in raw["methods"] if m["label"] in methods]
    raw["seeds"] = list(seeds)
    return parse_spec(raw)


def _cell(spec, method, seed):
    return next(c for c in spec.cells() if c["method"] == method and c["seed"] == seed)


def _add(study, state, start_s, end_s=None, cell=None, params=None):
    """A trial that started at ``start_s`` seconds (and ended at ``end_s``), recorded as the stores record it."""
    trial = FrozenTrial(number=0, trial_id=0, state=state, value=1.0 if state == TrialState.COMPLETE else None,
                        values=None, datetime_start=T0 + timedelta(seconds=start_s),
                        datetime_complete=None if end_s is None else T0 + timedelta(seconds=end_s),
                        params=params or {}, distributions={k: FloatDistribution(0, 1) for k in params or {}},
                        user_attrs={"slot": cell["slot"], "cell": cell} if cell else {}, system_attrs={},
                        intermediate_values={})
    study.add_trial(trial)


def _now(seconds):
    return (T0 + timedelta(seconds=seconds)).timestamp()


def _eta(study, spec, seconds):
    return eta_seconds(study, spec, _now(seconds))


def test_cells_run_side_by_side_are_not_counted_one_after_another():
    """Two workers, four SL cells of 1 000 s: two end at t=1 000 and two start; at t=1 500, 500 s are left
    (the old estimate, elapsed / finished x left, said 1 500)."""
    spec = _comparison(methods=("SL",), seeds=(0, 1, 2, 3))
    study = optuna.create_study()
    assert eta_seconds(study, spec, _now(0)) is None  # nothing finished: nothing to go by
    for seed in (0, 1):
        _add(study, TrialState.COMPLETE, 0, 1000, _cell(spec, "SL", seed))
    for seed in (2, 3):
        _add(study, TrialState.RUNNING, 1000, cell=_cell(spec, "SL", seed))
    assert _eta(study, spec, 1500) == (pytest.approx(500.0), [])
    assert progress(study, spec, _now(1500)).endswith("2/4 complete, 2 running, 0 pruned, 0 failed; ETA 8 min")


def test_each_waiting_cell_costs_its_own_methods_time():
    """SL cells take 2 000 s and SSL cells 300 s; two workers. Until an SL cell ends, its cost is a guess,
    and the progress line says so."""
    spec = _comparison()
    study = optuna.create_study()
    _add(study, TrialState.COMPLETE, 0, 300, _cell(spec, "SSL", 0))  # worker 2: SSL 0, SSL 1, then SL 1
    _add(study, TrialState.COMPLETE, 300, 600, _cell(spec, "SSL", 1))
    _add(study, TrialState.RUNNING, 0, cell=_cell(spec, "SL", 0))  # worker 1: SL 0 from the start
    _add(study, TrialState.RUNNING, 600, cell=_cell(spec, "SL", 1))
    assert _eta(study, spec, 700) == (pytest.approx((0 + 200) / 2), ["SL"])
    assert "(SL not yet timed: counted at the others' mean)" in progress(study, spec, _now(700))
    study = optuna.create_study()  # the same run, later: SL 0 ended at t=2 000
    _add(study, TrialState.COMPLETE, 0, 300, _cell(spec, "SSL", 0))
    _add(study, TrialState.COMPLETE, 300, 600, _cell(spec, "SSL", 1))
    _add(study, TrialState.COMPLETE, 0, 2000, _cell(spec, "SL", 0))
    _add(study, TrialState.RUNNING, 600, cell=_cell(spec, "SL", 1))
    assert _eta(study, spec, 2100) == (pytest.approx(2000 - 1500), [])
    _add(study, TrialState.COMPLETE, 600, 2600, _cell(spec, "SL", 1))
    assert eta_seconds(study, spec, _now(2600)) is None  # all done
    assert "ETA" not in progress(study, spec, _now(2600))


def test_a_sweeps_eta_counts_the_trials_not_yet_asked_for():
    spec = load_spec("table2-boundary-norm")
    study = optuna.create_study()
    for k in range(2):
        _add(study, TrialState.COMPLETE, 100 * k, 100 * k + 100, params={"x": 0.5})
    _add(study, TrialState.RUNNING, 200, params={"x": 0.5})
    assert spec.trials > 3
    # one running (30 s of its 100 done), spec.trials - 3 not yet asked for
    assert _eta(study, spec, 230) == (pytest.approx(70 + 100 * (spec.trials - 3)), [])
