"""A model's identity is recorded, not guessed: one RunIdentity in the run tags, the exported model and the
checkpoint; the train/test overlap check applies to every model form."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from configs.identity import RunIdentity
from configs.loader import load_config
from service.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_identity_round_trips_through_json_and_tags():
    config = load_config("intersection/hl-fast", ["network.activation=gelu", "trainer.seed=3"])
    summary = {"training": {"path": "/data/gt", "content_hash": "ab" * 32, "trajectories": 90, "points": 9},
               "validation": {"path": "/data/gt", "content_hash": "ab" * 32, "trajectories": 10, "points": 1}}
    ident = RunIdentity.from_config(config, training_data=summary)
    assert (ident.game, ident.types, ident.method, ident.method_label, ident.activation, ident.seed) == \
        ("intersection", ("a", "a"), "hybrid", "HL", "gelu", 3)
    assert [(d.role, d.trajectories) for d in ident.training_data] == [("training", 90), ("validation", 10)]
    assert RunIdentity.from_json(ident.to_json()) == ident
    tags = ident.to_tags()
    assert all(isinstance(v, str) for v in tags.values())
    assert tags["game"] == "intersection" and tags["types"] == "a,a" and tags["method"] == "hybrid"
    assert tags["preset"] == config.name and tags["nashlab.boundary_norm"] == config.method.boundary_norm
    assert RunIdentity.from_tags(tags) == ident
    assert RunIdentity.from_tags({"game": "intersection", "method": "hybrid"}) is None  # no identity recorded
    with pytest.raises(ValueError, match="^identity: "):
        RunIdentity.from_json(json.dumps({"game": "intersection"}))


def test_configs_identity_does_not_import_torch():
    code = "import sys, configs.identity; assert 'torch' not in sys.modules, 'torch imported'"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})


@pytest.fixture(scope="module")
def trained(real_test_set, tmp_path_factory):
    """A real two-step SL run trained (by `nashlab train`, a real process) on the test set itself."""
    workdir = tmp_path_factory.mktemp("trained")
    cmd = [sys.executable, "-m", "service.cli", "train", "intersection/sl-reference", "--data", str(real_test_set),
           "--workdir", str(workdir), "--set", "trainer.max_steps=2", "trainer.validate_every_steps=1",
           "trainer.log_every_steps=1", "trainer.checkpoint_every_steps=1", "network.width=8",
           "data.validation_share=0.34", "trainer.cpu_threads=1"]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MLFLOW_DISABLE_TELEMETRY": "true"}
    done = subprocess.run(cmd, cwd=workdir, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    run_id = next(line.split("=", 1)[1] for line in done.stdout.splitlines() if line.startswith("mlflow_run_id="))
    return workdir, run_id


@pytest.mark.slow
def test_every_model_form_carries_the_same_identity(trained, real_test_set):
    from mlflow.tracking import MlflowClient

    from evaluation.models import load_model

    workdir, run_id = trained
    uri = f"sqlite:///{workdir / 'mlflow.db'}"
    from_tags = RunIdentity.from_tags(MlflowClient(uri).get_run(run_id).data.tags)
    manifest = json.loads((real_test_set / "manifest.json").read_text())
    assert from_tags.method == "supervised" and from_tags.types == ("a", "a")
    assert {d.content_hash for d in from_tags.training_data} == {manifest["content_hash"]}
    folder = workdir / "checkpoints" / run_id
    for spec in (run_id, folder / "value_model.pt", folder / "final.ckpt", folder / "last.ckpt"):
        assert load_model(str(spec), tracking_uri=uri).info.identity == from_tags, spec


@pytest.mark.parametrize("form", ["run", "value_model.pt", "final.ckpt"])
def test_overlap_check_applies_to_every_model_form(form, trained, real_test_set, capsys):
    workdir, run_id = trained
    spec = run_id if form == "run" else str(workdir / "checkpoints" / run_id / form)
    argv = ["evaluate", "--model", spec, "--test", str(real_test_set), "--workdir", str(workdir), "--no-figure"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("nashlab evaluate: error: test: 3 of 3 test starts are in the model's training data"), err
    assert not (workdir / "evaluations").exists()  # refused before anything was written
