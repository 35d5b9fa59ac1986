"""A comparison's study resumed with more seeds (``nashlab paper --seeds N``) or more methods: the finished cells
keep their trials, only the new cells are enqueued; fewer seeds, a dropped or changed method, or any other change
are refused. No training."""

from __future__ import annotations

import optuna
import pytest

from configs.sweep_spec import load_spec, parse_spec
from sweeps import study as st


def _with_seeds(seeds, **changes):
    raw = load_spec("paper-table4").model_dump(mode="json")
    return parse_spec({**raw, "seeds": seeds, **changes})


def test_more_seeds_resume_the_study_and_enqueue_only_the_new_cells(tmp_path):
    storage = st.open_storage(st.default_storage(tmp_path))
    three = _with_seeds([0, 1, 2])
    study = st.open_study(three, storage, "--seeds")
    assert st.enqueue_cells(study, three.cells()) == 15
    for _ in range(15):  # every cell finished
        study.tell(study.ask(), 0.0)
    five = _with_seeds([0, 1, 2, 3, 4])
    st.check_study(five, storage, "--seeds")  # nothing refused, nothing changed
    assert study.user_attrs["spec"]["seeds"] == [0, 1, 2]
    grown = st.open_study(five, storage, "--seeds")
    assert grown.user_attrs["spec"]["seeds"] == [0, 1, 2, 3, 4]  # what its workers and the API read now
    assert st.enqueue_cells(grown, five.cells()) == 10  # seeds 3 and 4 of the five methods, nothing rerun
    waiting = [t.user_attrs["slot"] for t in grown.get_trials() if t.state == optuna.trial.TrialState.WAITING]
    assert sorted(waiting) == sorted(c["slot"] for c in five.cells() if c["seed"] >= 3)
    assert st.counts(grown)["complete"] == 15


def test_fewer_seeds_or_another_change_are_refused(tmp_path):
    storage = st.open_storage(st.default_storage(tmp_path))
    st.open_study(_with_seeds([0, 1, 2, 3]), storage, "--seeds")
    for check in (st.check_study, st.open_study):
        with pytest.raises(ValueError, match=r"^--seeds: study 'paper-table4' already holds the cells of seeds "
                                             r"\[0, 1, 2, 3\]; .*e\.g\. --seeds 4"):
            check(_with_seeds([0, 1, 2]), storage, "--seeds")
        with pytest.raises(ValueError, match=r"^spec: .*differs in: budget, seeds"):
            check(_with_seeds([0, 1, 2, 3, 4], budget={"steps": 100}), storage, "--seeds")
        with pytest.raises(ValueError, match=r"^spec: .*differs in: seeds"):  # without the flag, as before
            check(_with_seeds([0, 1, 2, 3, 4]), storage)
    assert st.open_study(_with_seeds([0, 1, 2, 3]), storage).user_attrs["spec"]["seeds"] == [0, 1, 2, 3]


def test_more_methods_resume_the_study_and_enqueue_only_the_new_methods_cells(tmp_path):
    storage = st.open_storage(st.default_storage(tmp_path))
    raw = load_spec("paper-table4").model_dump(mode="json")
    first = parse_spec({**raw, "methods": raw["methods"][:3]})
    study = st.open_study(first, storage)
    assert st.enqueue_cells(study, first.cells()) == 3 * len(first.seeds)
    for _ in range(3 * len(first.seeds)):
        study.tell(study.ask(), 0.0)
    grown_spec = parse_spec(raw)  # the spec edited: two methods added at the end, the first three unchanged
    grown = st.open_study(grown_spec, storage)
    assert [m["label"] for m in grown.user_attrs["spec"]["methods"]] == [m["label"] for m in raw["methods"]]
    assert st.enqueue_cells(grown, grown_spec.cells()) == 2 * len(first.seeds)
    new = {m["label"] for m in raw["methods"][3:]}
    waiting = [t.user_attrs["slot"] for t in grown.get_trials() if t.state == optuna.trial.TrialState.WAITING]
    assert sorted(waiting) == sorted(c["slot"] for c in grown_spec.cells() if c["method"] in new)
    # a method dropped or changed would orphan finished cells: refused, naming it
    changed = [dict(raw["methods"][0], overrides={"trainer.max_steps": 7}), *raw["methods"][1:]]
    for methods, label in ((raw["methods"][1:], raw["methods"][0]["label"]), (changed, raw["methods"][0]["label"])):
        with pytest.raises(ValueError, match=rf"^methods: study 'paper-table4' already holds the cells of {label}"):
            st.check_study(parse_spec({**raw, "methods": methods}), storage)
