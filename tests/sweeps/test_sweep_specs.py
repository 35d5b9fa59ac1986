"""Spec validation, budgets, the search space and the study bookkeeping (no training)."""

from __future__ import annotations

import subprocess
import sys
from collections import Counter
from pathlib import Path

import optuna
import pytest

from configs.loader import flatten, load_config
from configs.sweep_spec import ComparisonSpec, SweepSpec, list_specs, load_spec, load_spec_text, parse_spec
from configs.tracking_store import owner_tags
from service.sweep_cmd import parse_budget
from sweeps import study as st
from sweeps.compare import check_cells
from sweeps.space import check_space, suggest, trial_config

SHIPPED = list_specs()


def test_every_kind_of_spec_is_shipped():
    kinds = {load_spec(name).kind for name in SHIPPED}
    assert kinds == {"sweep", "comparison"}
    assert {"table2-activation", "table2-boundary-norm", "vh-hardening", "hl-fast-tuning", "compare-default",
            "compare-adaptive"} <= set(SHIPPED)


@pytest.mark.parametrize("name", [n for n in SHIPPED if load_spec(n).kind == "comparison"])
def test_shipped_comparison_cells_load_their_presets(name):
    check_cells(load_spec(name))


def test_the_adaptive_comparison_pairs_each_uniform_preset_with_its_adaptive_twin():
    spec = load_spec("compare-adaptive")
    presets = {m.label: m.preset for m in spec.methods}
    assert set(presets) == {"SSL", "SSL-adaptive", "VH", "VH-adaptive", "HL", "HL-adaptive"}
    assert spec.seeds == [0, 1, 2] and len(spec.cells()) == 18
    default = load_spec("compare-default")  # the same budget, data and tests: its uniform rows compare
    assert (spec.budget, spec.data, spec.tests, spec.ground_truth) == \
        (default.budget, default.data, default.tests, default.ground_truth)
    for label in ("SSL", "VH", "HL"):
        uniform, adaptive = flatten(load_config(presets[label])), flatten(load_config(presets[f"{label}-adaptive"]))
        changed = {k for k in set(uniform) | set(adaptive) if uniform.get(k) != adaptive.get(k)}
        assert changed == {"name", "description", "data.adaptive", "data.adaptive.share", "data.adaptive.pool_points",
                           "data.adaptive.refresh_steps", "data.adaptive.power"}, label


RESULT_SPECS = sorted((Path(__file__).resolve().parents[2] / "docs" / "results").glob("*/spec.yaml"))


@pytest.mark.parametrize("path", RESULT_SPECS, ids=lambda p: p.parent.name)
def test_the_specs_behind_docs_results_still_load(path):
    """A results page names the spec that made it: the spec must still run as written."""
    spec = load_spec(str(path))
    if spec.kind == "comparison":
        check_cells(spec)
    else:
        check_space(spec)


def test_docs_results_keeps_specs():
    assert len(RESULT_SPECS) >= 3


@pytest.mark.parametrize("name", [n for n in SHIPPED if load_spec(n).kind == "sweep"])
def test_shipped_sweep_spaces_fit_their_presets(name):
    check_space(load_spec(name))


def _sweep(**changes) -> dict:
    raw = load_spec("table2-boundary-norm").model_dump(mode="json")
    raw.update(changes)
    return raw


@pytest.mark.parametrize("change, field", [
    ({"trials": 0}, "trials"),
    ({"samplr": {"name": "tpe"}}, "samplr"),
    ({"sampler": {"name": "cmaes"}}, "sampler.name"),
    ({"search_space": {"network.width": {"kind": "int", "low": 8, "high": 4}}}, "search_space.network.width"),
    ({"search_space": {"network.width": {"kind": "int", "low": 8, "high": 64}}}, "sampler.name"),  # grid + range
    ({"search_space": {"network.sine_omega_0": {"kind": "choice", "values": [10.0], "when": {"x": 1}}}},
     "search_space.network.sine_omega_0.when"),
    ({"validation": {"n": 10, "domain": "gt", "seed": 0}}, "validation.seed"),  # same starts as data
    ({"name": "has space"}, "name"),
    ({"objectives": []}, "objectives"),
    ({"budget": {"steps": 0}}, "budget"),
    ({"pruner": {"name": "threshold"}}, "pruner"),
    ({"trials": 7}, "trials: the grid has 6 points"),
    ({"seeds": [0, 0]}, "seeds"),
    ({"seeds": []}, "seeds"),
    ({"seeds": [0, 1], "pruner": {"name": "median"}}, "pruner.name: a trial of several seeds"),
    ({"seed_aggregate": "best"}, "seed_aggregate"),
    ({"first_trials": [{"method.boundary_norm": "l1", "trainer.seed": 0, "network.width": 8}]},
     "first_trials[0].network.width: not a search_space key"),
    ({"first_trials": [{"method.boundary_norm": "l3", "trainer.seed": 0}]},
     "first_trials[0].method.boundary_norm: 'l3' is not one of"),
    ({"first_trials": [{"method.boundary_norm": "l1"}]}, "first_trials[0].trainer.seed: missing"),
    ({"first_trials": [{"method.boundary_norm": "l1", "trainer.seed": s} for s in (0, 1, 2, 0, 1, 2, 0)]},
     "first_trials: 7 configurations, more than trials = 6"),
])
def test_bad_sweep_specs_are_refused_naming_the_field(change, field):
    with pytest.raises(ValueError) as err:
        parse_spec(_sweep(**change))
    assert str(err.value).startswith(field), str(err.value)


def test_a_search_space_the_preset_refuses_is_named_before_any_trial():
    spec = parse_spec(_sweep(search_space={"network.activaton": {"kind": "choice", "values": ["tanh", "relu"]}},
                             trials=2))
    with pytest.raises(ValueError, match=r"^search_space\.network\.activaton"):
        check_space(spec)


def test_a_trajectory_cap_below_the_ground_truth_minimum_is_named_before_any_trial():
    """A wall-clock budget refuses, before anything starts, a data.max_trajectories (sampled, or a method's
    override) below ground_truth.min_trajectories, naming the search-space key or the cell; at or above the
    minimum, or under a steps budget (which buys no ground truth), it passes."""
    raw = load_spec("hl-ground-truth-share").model_dump(mode="json")
    check_space(parse_spec(raw))  # 250 and up against the shipped minimum of 50
    strict = parse_spec({**raw, "ground_truth": {**raw["ground_truth"], "min_trajectories": 300}})
    with pytest.raises(ValueError, match=r"^search_space\.data\.max_trajectories: .*data\.max_trajectories: 250 "
                                         r"is below the spec's ground_truth\.min_trajectories = 300"):
        check_space(strict)
    check_space(parse_spec({**raw, "ground_truth": {**raw["ground_truth"], "min_trajectories": 250}}))
    check_space(parse_spec({**raw, "ground_truth": {**raw["ground_truth"], "min_trajectories": 300},
                            "budget": {"steps": 2000}}))
    comparison = load_spec("compare-default").model_dump(mode="json")
    for method in comparison["methods"]:
        if method["label"] in ("HL", "PR"):
            method["overrides"] = {**method.get("overrides", {}), "data.max_trajectories": 10}
    with pytest.raises(ValueError, match=r"^data\.max_trajectories: 10 is below .*= 50.*\(cell HL\|a,a\|0\)"):
        check_cells(parse_spec(comparison))
    comparison["methods"] = [m for m in comparison["methods"] if m["label"] == "PR"]  # no ground truth: no cap
    check_cells(parse_spec(comparison))


def test_the_phase_split_key_moves_hl_s_boundary_and_window_start_together():
    raw = load_spec("hl-time-to-quality").model_dump(mode="json")
    spec = parse_spec(raw)
    config = trial_config(spec, {"hybrid.supervised_share": 0.5}, None)
    assert config.method.supervised_steps == config.data.time_window.start_step == config.trainer.max_steps // 2
    assert config.data.time_window.growth_steps == load_config("intersection/hl-fast").data.time_window.growth_steps
    rescaled = trial_config(spec, {"hybrid.supervised_share": 0.5}, 1200)  # a budget keeps the split
    assert rescaled.method.supervised_steps == rescaled.data.time_window.start_step == 600
    vh = parse_spec({**load_spec("vh-time-to-quality").model_dump(mode="json"), "first_trials": [],
                     "search_space": {"hybrid.supervised_share": {"kind": "choice", "values": [0.5]}}})
    with pytest.raises(ValueError, match=r"^search_space\.hybrid\.supervised_share: .*not a hybrid"):
        check_space(vh)
    wide = parse_spec({**raw, "first_trials": [],
                       "search_space": {"hybrid.supervised_share": {"kind": "float", "low": 0.5, "high": 1.0}}})
    with pytest.raises(ValueError, match=r"^search_space\.hybrid\.supervised_share"):
        check_space(wide)


def test_a_study_recorded_before_a_spec_field_was_added_is_still_the_same_spec(tmp_path):
    spec = load_spec("hl-fast-tuning")
    storage = st.open_storage(st.default_storage(tmp_path))
    study = st.open_study(spec, storage)
    old = {k: v for k, v in st.spec_record(spec).items() if k not in ("seeds", "seed_aggregate", "ground_truth")}
    study.set_user_attr("spec", old)  # as a study of an earlier nashlab recorded it
    st.check_study(spec, storage)
    st.open_study(spec, storage)
    with pytest.raises(ValueError, match=r"^spec: .*differs in: seeds"):
        st.check_study(parse_spec({**spec.model_dump(mode="json"), "seeds": [0]}), storage)


def test_yaml_python_tags_are_refused():
    with pytest.raises(ValueError, match="^spec: not valid YAML"):
        load_spec_text("kind: sweep\nname: !!python/object/apply:os.system ['true']\n")


def test_comparison_cells_and_disjoint_sets():
    spec = load_spec("compare-default")
    assert isinstance(spec, ComparisonSpec)
    cells = spec.cells()
    assert len(cells) == 15 and len({c["slot"] for c in cells}) == 15  # 5 methods x 3 seeds
    raw = spec.model_dump(mode="json")
    raw["tests"][1]["seed"] = raw["data"]["seed"]
    raw["tests"][1]["domain"] = raw["data"]["domain"]
    with pytest.raises(ValueError, match=r"^tests\[1\]\.seed"):
        parse_spec(raw)


@pytest.mark.parametrize("text, budget", [("600s", {"seconds": 600}), ("10m", {"seconds": 600}),
                                          ("2000steps", {"steps": 2000}), ("steps=2000", {"steps": 2000}),
                                          ("points=5e6", {"points": 5_000_000}), ("1500", {"steps": 1500})])
def test_budget_flag(text, budget):
    assert parse_budget(text) == budget


@pytest.mark.parametrize("text", ["", "ten minutes", "-5s", "steps=1.5", "points=2m"])
def test_bad_budget_flag(text):
    with pytest.raises(ValueError, match="^--budget"):
        parse_budget(text)


def test_conditional_parameters_and_hardening_keys():
    raw = load_spec("vh-hardening").model_dump(mode="json")
    raw["search_space"]["network.activation"] = {"kind": "choice", "values": ["sine"]}
    raw["search_space"]["network.sine_omega_0"] = {"kind": "float", "low": 5.0, "high": 40.0,
                                                  "when": {"network.activation": "sine"}}
    spec = parse_spec(raw)
    assert isinstance(spec, SweepSpec)
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=3), directions=["minimize"] * 2)
    values = suggest(study.ask(), spec)
    assert "network.sine_omega_0" in values
    config = trial_config(spec, values, 600)
    gamma = config.method.hardening_gamma
    assert gamma.n_values == values["hardening.levels"]
    assert gamma.kind == values["hardening.spacing"]
    assert gamma.levels()[0] == pytest.approx(values["hardening.gamma_start"])
    assert gamma.levels()[-1] == pytest.approx(values["hardening.gamma_end"])
    assert config.network.sine_omega_0 == values["network.sine_omega_0"]
    assert config.trainer.max_steps == 600 and gamma.end_step <= 600


@pytest.mark.parametrize("levels", [27, 50, 7])
def test_hardening_levels_span_the_base_staircase_whether_or_not_they_divide_it(levels):
    """vh-fast's staircase is 50 x 960 = 48 000 steps; 27 levels of 48 000 // 27 = 1 777 would end 21 steps
    early and hold the last gamma for a stretch of its own (vh-time-to-quality's trials ran so)."""
    spec = load_spec("vh-time-to-quality")
    gamma = trial_config(spec, {"hardening.levels": levels}, None).method.hardening_gamma
    counts = Counter(gamma.index_at(k) for k in range(48_000))
    assert gamma.end_step == 48_000 and sorted(counts) == list(range(levels))
    assert max(counts.values()) - min(counts.values()) <= 1


def test_enqueue_is_idempotent_and_retries_failed_cells(tmp_path):
    storage = st.open_storage(st.default_storage(tmp_path))
    spec = load_spec("compare-default")
    study = st.open_study(spec, storage)
    assert st.enqueue_cells(study, spec.cells()) == 15
    assert st.enqueue_cells(study, spec.cells()) == 0
    trial = study.ask()  # takes the first waiting cell
    study.tell(trial, state=optuna.trial.TrialState.FAIL)
    assert st.enqueue_cells(study, spec.cells()) == 1
    assert st.counts(study)["waiting"] == 15


def test_a_study_of_the_same_name_with_another_spec_is_refused(tmp_path):
    storage = st.open_storage(st.default_storage(tmp_path))
    st.open_study(load_spec("compare-default"), storage)
    raw = load_spec("compare-default").model_dump(mode="json")
    raw["seeds"] = [0]
    with pytest.raises(ValueError, match=r"^spec: .*differs in: seeds"):
        st.open_study(parse_spec(raw), storage)


def test_reaper_fails_trials_of_dead_processes_only(tmp_path):
    storage = st.open_storage(st.default_storage(tmp_path))
    study = st.open_study(load_spec("compare-default"), storage)
    dead = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(0.5)"])
    dead_owner = owner_tags(dead.pid)
    dead.wait()
    orphan, alive = study.ask(), study.ask()
    orphan.set_user_attr("owner", dead_owner)
    alive.set_user_attr("owner", owner_tags())
    assert st.reap(study, storage) == [orphan.number]
    states = {t.number: t.state for t in study.get_trials()}
    assert states[orphan.number] == optuna.trial.TrialState.FAIL
    assert states[alive.number] == optuna.trial.TrialState.RUNNING


def test_fail_and_retry_wins_once_retries_the_cell_and_fails_its_mlflow_run(tmp_path):
    """Two processes that both decide a trial is dead: one fails and retries it, the other does nothing."""
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    client = MlflowClient(tracking_uri=uri)
    run_id = client.create_run(client.create_experiment("x")).info.run_id
    storage = st.open_storage(st.default_storage(tmp_path))
    study = st.open_study(load_spec("compare-default"), storage)
    st.enqueue_cells(study, load_spec("compare-default").cells())
    trial = study.ask()
    trial.set_user_attr("mlflow_run_id", run_id)
    frozen = storage.get_trial(trial._trial_id)
    assert st.fail_and_retry(study, storage, frozen, "worker gone", uri)
    assert not st.fail_and_retry(study, storage, frozen, "worker gone", uri)  # already FAIL: no second retry
    trials = study.get_trials()
    assert trials[trial.number].state == optuna.trial.TrialState.FAIL
    assert trials[trial.number].user_attrs["failure"] == "worker gone"
    retried = [t for t in trials if t.user_attrs.get("retry_of") == trial.number]
    assert len(retried) == 1 and retried[0].user_attrs["slot"] == trial.user_attrs["slot"]
    assert retried[0].user_attrs["attempt"] == 2
    assert client.get_run(run_id).info.status == "FAILED"
    # killed while evaluating: its training run had already finished; it is failed all the same
    finished = client.create_run(client.get_experiment_by_name("x").experiment_id).info.run_id
    client.set_terminated(finished, "FINISHED")
    second = study.ask()
    second.set_user_attr("mlflow_run_id", finished)
    assert st.fail_and_retry(study, storage, storage.get_trial(second._trial_id), "killed in evaluation", uri)
    assert client.get_run(finished).info.status == "FAILED"


def test_storage_urls():
    with pytest.raises(ValueError, match="^--storage: SQLite"):
        st.open_storage("sqlite:///x.db")
    with pytest.raises(ValueError, match="^--storage: "):
        st.open_storage("redis://x")
    assert st.mask("postgresql+psycopg://u:secret@h/db") == "postgresql+psycopg://u:***@h/db"


def test_reaper_fails_a_trial_no_worker_claimed(tmp_path, monkeypatch):
    """A worker killed between taking a trial and recording itself leaves an ownerless RUNNING trial."""
    storage = st.open_storage(st.default_storage(tmp_path))
    study = st.open_study(load_spec("compare-default"), storage)
    orphan = study.ask()
    assert st.reap(study, storage) == []  # young: its worker may be about to claim it
    monkeypatch.setattr(st, "OWNERLESS_S", 0)
    assert st.reap(study, storage) == [orphan.number]


def test_a_spec_of_the_other_kind_names_the_right_command():
    with pytest.raises(ValueError, match=r"^kind: this is a sweep spec, not a comparison; run it with nashlab sweep"):
        load_spec("table2-activation", "comparison")


def test_each_type_configuration_of_a_comparison_takes_its_own_output_scale_and_normalisers():
    from configs import load_config
    from sweeps.compare import cell_config

    spec = load_spec("paper-table1")
    datasets = {f"data/{t}": "not-generated-yet" for t in spec.types}
    for cell in spec.cells():
        if cell["method"] != "HL":
            continue
        config = cell_config(spec, cell, datasets)
        reference = load_config("intersection/hl-reference", types=cell["types"])
        assert list(config.game.params["types"]) == cell["types"].split(",")
        # the type configuration's own output scale and normalisers, on the fast schedule
        assert config.network.output_scale == reference.network.output_scale
        assert config.method.normalisers == reference.method.normalisers
        assert config.trainer.max_steps == load_config("intersection/hl-fast").trainer.max_steps
        assert config.name == "intersection/hl-fast"
    na_na = load_config("intersection/sl-fast", types="na,na")
    assert na_na.method.normalisers.value.value_at(0) == 80 and na_na.network.output_scale == 0.1


def test_a_sweep_at_other_types_takes_their_output_scale_and_normalisers():
    raw = load_spec("table2-activation").model_dump(mode="json")
    raw["types"] = "na,na"
    spec = parse_spec(raw)
    for preset, scale, normalisers in (("intersection/hl-fast", 0.1, [80, 120, 2.5, 200]),
                                       ("intersection/ssl-fast", 0.1, [2.5, 200])):
        config = trial_config(spec, {"preset": preset, "network.activation": "gelu"}, None)
        assert list(config.game.params["types"]) == ["na", "na"] and config.network.output_scale == scale
        assert [s.value_at(0) for _, s in config.method.normalisers] == normalisers
        assert config.network.activation == "gelu"


@pytest.mark.parametrize("change, words", [
    ({"presets_by_types": {"na,na": "intersection/sl-fast-na-na"}}, "methods.0: presets_by_types: no longer a key"),
    ({"preset": "intersection/sl-fast-na-na"}, "methods.0.preset: 'intersection/sl-fast-na-na' is no longer a preset "
                                               "of its own; write intersection/sl-fast with types na,na"),
    ({"preset": "intersection/sl-fats"}, "methods.0.preset: 'intersection/sl-fats' is neither a shipped preset"),
])
def test_a_comparison_naming_a_retired_or_unknown_preset_is_refused_when_read(change, words):
    raw = load_spec("compare-default").model_dump(mode="json")
    raw["methods"][0].update(change)
    with pytest.raises(ValueError) as err:
        parse_spec(raw)
    assert str(err.value).startswith(words), str(err.value)


@pytest.mark.parametrize("change, words", [
    ({"base": "intersection/hl-fast-a-na"}, "base: 'intersection/hl-fast-a-na' is no longer a preset of its own; "
                                            "write intersection/hl-fast with types a,na"),
    ({"search_space": {"preset": {"kind": "choice", "values": ["intersection/hl-fast", "intersection/ssl-fast-a-na"]},
                       "network.activation": {"kind": "choice", "values": ["tanh"]}}, "trials": 2},
     "search_space.preset.values[1]: 'intersection/ssl-fast-a-na' is no longer a preset of its own"),
    ({"preset_overrides": {"intersection/sl-fast-na-a": {}}}, "preset_overrides.intersection/sl-fast-na-a: "),
])
def test_a_sweep_naming_a_retired_preset_is_refused_when_read(change, words):
    raw = load_spec("table2-activation").model_dump(mode="json")
    raw.update(change)
    with pytest.raises(ValueError) as err:
        parse_spec(raw)
    assert str(err.value).startswith(words), str(err.value)


def test_a_method_restricted_to_some_types_runs_only_those_cells():
    raw = load_spec("paper-table1").model_dump(mode="json")
    raw["seeds"] = [0]
    raw["methods"][0]["types"] = ["na,na"]  # SL: one pair only; the other methods on all four
    spec = parse_spec(raw)
    first = spec.methods[0].label
    slots = [c["slot"] for c in spec.cells()]
    assert [s for s in slots if s.startswith(first + "|")] == [f"{first}|na,na|0"]
    assert len(slots) == 1 + 4 * (len(spec.methods) - 1)
    check_cells(spec)  # every remaining cell still builds its config
    raw["methods"][0]["types"] = ["a,b"]
    with pytest.raises(ValueError, match=rf"methods\.{first}\.types: 'a,b' is not one of types"):
        parse_spec(raw)
    raw["methods"][0]["types"] = ["a,a", "a,a"]
    with pytest.raises(ValueError, match=rf"methods\.{first}\.types: must be unique"):
        parse_spec(raw)


def test_a_preset_budget_trains_each_method_on_its_own_schedule(tmp_path):
    from configs import Budget, load_config
    from service.sweep_cmd import parse_budget
    from sweeps.compare import spend

    assert parse_budget("preset") == {"preset": True}
    config = load_config("intersection/hl-fast")
    assert Budget(preset=True).to_steps(config) == config.trainer.max_steps == 120_000
    plan = spend(config, Budget(preset=True), tmp_path)
    assert plan.config.trainer.max_steps == 120_000 and plan.config.method == config.method
    assert plan.params["budget.mode"] == "preset" and plan.max_time is None
    with pytest.raises(ValueError, match="exactly one"):
        Budget(preset=True, steps=10)


@pytest.mark.parametrize("change, field", [
    ({"network.depth": 6}, "first_trials[0].network.depth: 6 is not an integer"),
    ({"network.depth": 4.0}, "first_trials[0].network.depth: 4.0 is not an integer"),
    ({"hybrid.supervised_share": 0.7}, "first_trials[0].hybrid.supervised_share: 0.7 is not one of"),
])
def test_a_first_trial_outside_the_search_space_is_refused_naming_the_key(change, field):
    raw = load_spec("hl-time-to-quality").model_dump(mode="json")
    raw["first_trials"][0].update(change)
    with pytest.raises(ValueError) as err:
        parse_spec(raw)
    assert str(err.value).startswith(field), str(err.value)


def test_a_first_trial_sets_exactly_its_active_keys():
    raw = _sweep(search_space={"network.activation": {"kind": "choice", "values": ["tanh", "sine"]},
                               "network.sine_omega_0": {"kind": "float", "low": 1.0, "high": 30.0,
                                                        "when": {"network.activation": "sine"}}},
                 sampler={"name": "tpe"})
    parse_spec({**raw, "first_trials": [{"network.activation": "tanh"},
                                        {"network.activation": "sine", "network.sine_omega_0": 10.0}]})
    with pytest.raises(ValueError, match=r"^first_trials\[0\].network.sine_omega_0: inactive here"):
        parse_spec({**raw, "first_trials": [{"network.activation": "tanh", "network.sine_omega_0": 10.0}]})
    with pytest.raises(ValueError, match=r"^first_trials\[0\].network.sine_omega_0: missing"):
        parse_spec({**raw, "first_trials": [{"network.activation": "sine"}]})
