"""Training runs end to end: exact resume, MLflow tracking read back, the CLI, every preset, budgets."""

from __future__ import annotations

import warnings
from datetime import timedelta

import pytest
import torch

from configs import list_presets, load_config
from datamodules.synthetic import write_synthetic_dataset
from service.cli import main
from service.train_cmd import parse_duration
from training.fit import fit


@pytest.mark.parametrize("preset, extra", [
    ("intersection/hl-reference", ["method.supervised_steps=3", "data.time_window={start_step: 3, growth_steps: 4}",
                                   "data.supervised_batch=64",
                                   "optimiser.learning_rate={kind: cosine, start: 1e-3, end: 1e-4, steps: 10}"]),
    ("intersection/pr-fast", ["method.rollout_starts=8", "method.rollout_steps=5", "method.resample_share=0.5",
                              "method.resample_pool=12",
                              "optimiser.learning_rate={kind: cosine, start: 1e-3, end: 1e-4, steps: 10}"]),
    # PR with every further ingredient: the checkpoint at step 4 falls inside a set of fitted targets (drawn at 2)
    ("intersection/pr-pno-fast", ["method.rollout_starts=8", "method.rollout_steps=5", "method.pretrain_steps=2",
                                  "method.target_refresh_steps=3", "data.collocation_points=64",
                                  "data.terminal_points=8", "data.time_window={start_step: 2, growth_steps: 4}",
                                  "optimiser.learning_rate={kind: cosine, start: 1e-3, end: 1e-4, steps: 10}"]),
    # and with the costate head and learnable slopes (parameters of their own, in the optimiser's state)
    ("intersection/pr-pno-fast", ["method.rollout_starts=8", "method.rollout_steps=5", "method.pretrain_steps=2",
                                  "method.target_refresh_steps=3", "data.collocation_points=64",
                                  "data.terminal_points=8", "data.time_window={start_step: 2, growth_steps: 4}",
                                  "method.costate_head=true", "method.normalisers.costate_consistency=4",
                                  "network.slope_scale=10",
                                  "optimiser.learning_rate={kind: cosine, start: 1e-3, end: 1e-4, steps: 10}"]),
    ("narrow_road/vh-reference", ["data.time_window={start_step: 1, growth_steps: 3}",
                                  "method.hardening_gamma={kind: geometric, start: 0.01, end: 5, n_values: 5, "
                                  "steps_per_value: 2}"]),
])
def test_resume_from_a_mid_run_checkpoint_gives_the_uninterrupted_weights(preset, extra, quick_config, tmp_path,
                                                                         request):
    data = request.getfixturevalue("intersection_data" if preset.startswith("intersection") else "narrow_road_data")
    config = quick_config(preset, data, extra=extra + ["trainer.max_steps=10", "trainer.checkpoint_every_steps=4",
                                                       "trainer.validate_every_steps=3"])
    whole = fit(config, workdir=tmp_path / "whole", tracking=None, progress=False)
    killed = fit(config, workdir=tmp_path / "killed", tracking=None, progress=False, stop_after_steps=6)
    mid_run = killed.checkpoint.parent / "step-4.ckpt"  # the periodic checkpoint written inside the loop
    assert torch.load(mid_run, weights_only=False)["global_step"] == 4
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        resumed = fit(config, workdir=tmp_path / "resumed", tracking=None, progress=False, resume_from=str(mid_run))
    # the resume is exact (below), so Lightning's "not resumable ... unreliable results" must not be shown
    assert not [str(w.message) for w in caught if "not resumable" in str(w.message)]
    assert whole.steps == resumed.steps == 10
    expected = torch.load(whole.checkpoint, weights_only=False)
    got = torch.load(resumed.checkpoint, weights_only=False)
    for name, value in expected["state_dict"].items():
        assert torch.equal(value, got["state_dict"][name]), name
    for a, b in zip(expected["optimizer_states"][0]["state"].values(), got["optimizer_states"][0]["state"].values()):
        assert all(torch.equal(a[k], b[k]) for k in a)


def test_cli_run_is_tracked_in_mlflow_with_params_metrics_artifacts_inputs_and_tags(intersection_data, workdir,
                                                                                   quick_config):
    from mlflow import MlflowClient

    from configs import flatten
    from modules.export import load_value_model

    quick = ["--set", "trainer.max_steps=6", "method.supervised_steps=3",
             "data.time_window={start_step: 3, growth_steps: 2}", "data.collocation_points=256",
             "data.terminal_points=16", "trainer.validate_every_steps=3", "trainer.log_every_steps=1",
             "data.validation_share=0.34"]
    assert main(["train", "intersection/hl-reference", "--data", str(intersection_data), "--workdir", str(workdir),
                 *quick]) == 0
    vh = ["--set", "trainer.max_steps=4", "data.time_window={start_step: 1, growth_steps: 2}",
          "method.hardening_gamma={kind: linear, start: 1, end: 5, n_values: 2, steps_per_value: 2}",
          "data.collocation_points=256", "data.terminal_points=16", "trainer.log_every_steps=1",
          "trainer.validate_every_steps=2"]
    assert main(["train", "intersection/vh-reference", "--data", str(intersection_data), "--workdir", str(workdir),
                 "--max-time", "10m", *vh]) == 0

    client = MlflowClient(f"sqlite:///{workdir / 'mlflow.db'}")
    experiment = client.get_experiment_by_name("nashlab")
    runs = {r.data.tags["method"]: r for r in client.search_runs([experiment.experiment_id])}
    assert set(runs) == {"hybrid", "value_hardening"} and all(r.info.status == "FINISHED" for r in runs.values())
    hl = runs["hybrid"]
    config = load_config("intersection/hl-reference", [q for q in quick[1:]] + [f"data.dataset={intersection_data}"])
    for key, value in flatten(config).items():
        assert hl.data.params[key] == value, key
    assert len(hl.data.params["run.training_content_hash"]) == 64
    assert {"train/loss", "train/loss_value", "train/loss_costate", "train/loss_boundary", "train/loss_hji",
            "train/time_window", "train/lr", "val/value_mae", "val/value_median_abs_error", "val/costate_mae",
            "val/hji_residual_mean_abs", "val/hji_residual_median_abs",
            "val/hji_residual_max_abs"} <= set(hl.data.metrics)
    assert len(client.get_metric_history(hl.info.run_id, "train/loss")) == 6
    assert "train/hardening_gamma" in runs["value_hardening"].data.metrics
    assert runs["value_hardening"].data.params["run.max_time"] == "0:10:00"
    assert hl.data.tags["game"] == "intersection" and hl.data.tags["types"] == "a,a"
    assert len(hl.data.tags["mlflow.source.git.commit"]) in (40, len("unknown"))
    artifacts = {a.path for a in client.list_artifacts(hl.info.run_id)}
    artifacts |= {a.path for top in ("checkpoints", "model") for a in client.list_artifacts(hl.info.run_id, top)}
    assert {"config.yaml", "checkpoints/final.ckpt", "model/value_model.pt"} <= artifacts
    inputs = hl.inputs.dataset_inputs
    assert len(inputs) == 1 and inputs[0].tags[0].value == "training,validation"  # split by trajectory
    assert inputs[0].dataset.digest == hl.data.params["run.training_content_hash"][:32]

    model_file = client.download_artifacts(hl.info.run_id, "model/value_model.pt", str(workdir / "download"))
    ckpt_file = client.download_artifacts(hl.info.run_id, "checkpoints/final.ckpt", str(workdir / "download"))
    x, t = torch.tensor([[16.0, 20.0, 17.0, 21.0], [60.0, 30.0, 40.0, 18.0]]), torch.tensor([0.0, 2.0])
    assert torch.allclose(load_value_model(model_file)(t, x), load_value_model(ckpt_file)(t, x))


@pytest.mark.parametrize("argv, words", [
    (["train", "intersection/nope"], ["preset", "intersection/hl-reference"]),
    (["train", "toy/sl", "--set", "network.activation=swish"], ["network.activation", "swish"]),
    (["train", "toy/sl", "--set", "trainer.max_steps=x"], ["trainer.max_steps", "integer"]),
    (["train", "intersection/sl-reference"], ["data.dataset", "--data DIR"]),
    (["train", "toy/sl", "--max-time", "soon"], ["--max-time", "20m"]),
    (["train", "toy/sl", "--resume", "missing.ckpt"], ["--resume", "missing.ckpt"]),
])
def test_cli_input_errors_are_one_line_with_exit_code_2(argv, words, workdir, capsys):
    assert main([*argv, "--workdir", str(workdir)]) == 2
    message = capsys.readouterr().err
    assert message.count("\n") == 1 and all(w in message for w in words), message
    assert not (workdir / "mlflow.db").exists()  # refused before any run was created


def test_parse_duration():
    assert parse_duration("20m") == timedelta(minutes=20) and parse_duration("1h30m") == timedelta(minutes=90)
    assert parse_duration("90s") == timedelta(seconds=90) and parse_duration("01:00:05") == timedelta(seconds=3605)


def test_max_time_stops_the_run_and_still_exports(quick_config, intersection_data, workdir):
    config = quick_config("intersection/sl-reference", intersection_data, extra=["trainer.validate_every_steps=1000"])
    result = fit(config, workdir=workdir, tracking=None, progress=False, max_time=timedelta(seconds=2))
    assert 0 < result.steps < config.trainer.max_steps and result.value_model.exists()


@pytest.fixture(scope="session")
def synthetic_data(tmp_path_factory):
    """A synthetic dataset per game configuration (presets only need the format, not the truth)."""
    made = {}

    def get(config):
        key = (config.game.name, repr(sorted(config.game.params.items())))
        if key not in made:
            made[key] = tmp_path_factory.mktemp("synthetic")
            write_synthetic_dataset(made[key], config.game.build(), 4)
        return made[key]

    return get


@pytest.mark.parametrize("preset", list_presets())
def test_every_shipped_preset_runs_two_steps(preset, quick_config, synthetic_data, workdir):
    config = load_config(preset)
    dataset = None if config.game.name == "toy" else synthetic_data(config)
    if config.game.name != "toy":
        config = quick_config(preset, dataset)
    result = fit(config, workdir=workdir, tracking=None, progress=False, stop_after_steps=2)
    assert result.steps == 2 and result.checkpoint.exists()


@pytest.mark.slow
def test_fresh_sqlite_store_initialised_by_two_processes_at_once(tmp_path):
    """Two trainings started together on a new work directory both get their store (a real race)."""
    import subprocess
    import sys

    from configs.workdir import default_tracking_uri

    uri = default_tracking_uri(tmp_path)
    code = ("import sys; from configs.workdir import initialise_tracking_store as i; i(sys.argv[1]); "
            "from mlflow.tracking import MlflowClient as C; C(sys.argv[1]).create_experiment(sys.argv[2])")
    procs = [subprocess.Popen([sys.executable, "-c", code, uri, f"e{k}"], stderr=subprocess.PIPE, text=True)
             for k in range(3)]
    errors = [p.communicate(timeout=300)[1] for p in procs]
    assert all(p.returncode == 0 for p in procs), errors


def test_a_checkpoint_of_any_name_loads_with_what_it_was_trained_on(quick_config, intersection_data, workdir):
    import shutil

    from evaluation.models import load_model

    config = quick_config("intersection/sl-reference", intersection_data, extra=["trainer.max_steps=2"])
    result = fit(config, workdir=workdir, tracking=None, progress=False)
    renamed = shutil.copy(result.checkpoint, workdir / "model.pt")
    for path in (result.checkpoint, renamed):
        loaded = load_model(str(path))
        assert loaded.info.kind == "checkpoint" and loaded.info.game == "intersection"
        assert loaded.info.types == ("a", "a") and loaded.info.method == "SL"
        assert [item["path"] for item in loaded.info.training_data] == [intersection_data]


@pytest.mark.parametrize("keep, expected", [(False, ["step-9.ckpt"]),
                                            (True, ["step-3.ckpt", "step-6.ckpt", "step-9.ckpt"])])
def test_keep_checkpoints_keeps_every_periodic_checkpoint_with_its_own_weights(keep, expected, quick_config,
                                                                               tmp_path):
    """``trainer.keep_checkpoints`` (what evaluating VH at each gamma level needs) keeps step-3/6/9, each at its
    own step with its own weights; by default only the newest periodic checkpoint is kept."""
    config = quick_config("narrow_road/vh-reference", extra=[
        "data.time_window={start_step: 1, growth_steps: 2}", "trainer.max_steps=10",
        "trainer.checkpoint_every_steps=3",
        "method.hardening_gamma={kind: linear, start: 0.01, end: 5, n_values: 5, steps_per_value: 2}",
        f"trainer.keep_checkpoints={str(keep).lower()}"])
    result = fit(config, workdir=tmp_path, tracking=None, progress=False, export=False)
    kept = sorted(p.name for p in result.checkpoint.parent.glob("step-*.ckpt"))
    assert kept == expected
    states = [torch.load(result.checkpoint.parent / name, weights_only=False) for name in kept]
    assert [s["global_step"] for s in states] == [int(name[5:-5]) for name in kept]
    if keep:
        first, last = states[0]["state_dict"], states[-1]["state_dict"]
        assert any(not torch.equal(first[k], last[k]) for k in first)


def _progress_lines(caplog, run) -> list[str]:
    import logging

    caplog.clear()
    with caplog.at_level(logging.INFO, logger="training.fit"):
        run()
    return [r.getMessage() for r in caplog.records if r.getMessage().startswith("step ")]


@pytest.mark.parametrize("every, lines", [(0.0, 20), (3600.0, 2)])
def test_progress_without_a_terminal_is_log_lines_at_the_first_step_every_interval_and_the_end(
        every, lines, workdir, caplog, monkeypatch):
    """Where stderr is not a terminal (a pipe, a log file): no bar, but one log line per interval (with 0 s:
    every step), the first step's and the last (once); a resumed run starts its lines at its own first step;
    ``progress=False`` (sweep workers) logs none."""
    import sys

    import training.fit

    monkeypatch.setattr(sys.stderr, "isatty", lambda: False)  # also under pytest -s at a terminal
    monkeypatch.setattr(training.fit, "PIPED_PROGRESS_SECONDS", every)
    config = load_config("toy/sl", ["trainer.max_steps=20", "trainer.validate_every_steps=20",
                                    "trainer.checkpoint_every_steps=6", "trainer.log_every_steps=5"])
    progress = _progress_lines(caplog, lambda: fit(config, workdir=workdir, tracking=None, progress=True))
    assert len(progress) == lines, progress
    assert progress[0].startswith("step 1/20 (5%)") and "steps/s" in progress[0] and "ETA" in progress[0]
    assert progress[-1].startswith("step 20/20 (100%), train/loss ") and "ETA" not in progress[-1]
    half = _progress_lines(caplog, lambda: fit(config, workdir=workdir / "half", tracking=None, progress=True,
                                               stop_after_steps=6))
    assert half[-1].startswith("step 6/6 (100%)")  # the trainer's end: where stop_after_steps stops it
    checkpoint = next((workdir / "half" / "checkpoints").rglob("step-6.ckpt"))
    resumed = _progress_lines(caplog, lambda: fit(config, workdir=workdir / "half", tracking=None, progress=True,
                                                  resume_from=str(checkpoint)))
    assert resumed[0].startswith("step 7/20 (35%)") and resumed[-1].startswith("step 20/20 (100%)")
    assert _progress_lines(caplog, lambda: fit(config, workdir=workdir / "quiet", tracking=None,
                                               progress=False)) == []


@pytest.mark.slow
def test_train_through_a_pipe_prints_progress_lines_not_a_bar(tmp_path):
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "service.cli", "train", "toy/sl", "--set", "trainer.max_steps=50",
                           "--workdir", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert "\r" not in done.stderr and "step 1/50 (2%)" in done.stderr and "step 50/50 (100%)" in done.stderr
    assert "litlogger" not in done.stderr  # Lightning's advert, filtered out
    assert "LeafSpec" not in done.stderr  # torch's deprecation warning about Lightning's code, filtered out
