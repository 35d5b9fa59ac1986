"""Samples of a seeded sweep are drawn per trial (``sweeps.study.ask``), not from one random stream per process.

Every worker process loads the study with a sampler seeded ``sampler.seed``, so before this each drew the same
sequence: hl-time-to-quality with two workers (2026-12-24) trained trials 1 and 3, 2 and 4, 5 and 6 on the
same configurations, three of its eight trials wasted (a relaunch would have repeated the first ones too)."""

from __future__ import annotations

import optuna

from configs.sweep_spec import load_spec
from sweeps import study as st
from sweeps.space import suggest


def _workers(tmp_path, name="hl-time-to-quality", count=2):
    storage = st.open_storage(f"journal:{tmp_path / 'journal.log'}")
    spec = load_spec(name)
    st.open_study(spec.model_copy(update={"first_trials": []}), storage)
    return spec.model_copy(update={"first_trials": []}), [st.load_study(spec.name, storage)[0] for _ in range(count)]


def test_two_workers_of_one_seeded_sweep_draw_different_configurations(tmp_path):
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    spec, (one, other) = _workers(tmp_path)
    drawn = []
    for _ in range(3):  # each worker's k-th trial: the same k-th draw of its sampler before
        for study in (one, other):
            drawn.append(suggest(st.ask(study, spec), spec))
    assert len({tuple(sorted(d.items())) for d in drawn}) == len(drawn), drawn


def test_a_trials_sample_is_a_function_of_the_seed_and_its_number(tmp_path):
    """The same study history and trial number draw the same configuration in any process; another seed
    another one."""
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    spec, (first,) = _workers(tmp_path / "a", count=1)
    _, (again,) = _workers(tmp_path / "b", count=1)
    drawn = suggest(st.ask(first, spec), spec)
    assert suggest(st.ask(again, spec), spec) == drawn
    reseeded = spec.model_copy(update={"sampler": spec.sampler.model_copy(update={"seed": 1})})
    _, (other,) = _workers(tmp_path / "c", count=1)
    assert suggest(st.ask(other, reseeded), reseeded) != drawn  # trial 0 of another seed
    assert st.trial_seed(0, 1) != st.trial_seed(0, 2) != st.trial_seed(1, 1)
