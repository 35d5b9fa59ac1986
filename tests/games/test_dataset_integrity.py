"""Damaged datasets: a rerun of `nashlab generate` regenerates what is damaged and ends with the undamaged
run's content hash; loading a damaged dataset (train, evaluate) fails with one line naming the file."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import pandas as pd
import pytest
import torch

from games.pmp import dataset as ds
from service.cli import main


def _args(seed: int) -> list[str]:
    return ["intersection", "--types", "a,a", "--n", "6", "--seed", str(seed), "--shard-size", "2", "--no-progress"]


ARGS = _args(3)
SHARD = 1  # the shard the tests damage (of 3)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "service.cli", *map(str, args)], capture_output=True, text=True,
                          env={**os.environ, "MLFLOW_HTTP_REQUEST_MAX_RETRIES": "0"}, timeout=600)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("integrity") / "reference"
    assert main(["generate", *ARGS, "--out", str(out)]) == 0
    return out


def _copy(reference: Path, tmp_path: Path) -> Path:
    out = tmp_path / "ds"
    shutil.copytree(reference, out)
    return out


def _parquet(out: Path) -> Path:
    return ds.shard_paths(out, SHARD)[0]


def _truncate(out: Path) -> None:
    path = _parquet(out)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _flip(out: Path) -> None:
    path = _parquet(out)
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 8] = bytes(b ^ 0xFF for b in data[middle:middle + 8])
    path.write_bytes(bytes(data))


DAMAGE = {
    "truncated": (_truncate, "is damaged: its sha256 differs"),
    "bytes flipped": (_flip, "is damaged: its sha256 differs"),
    "parquet deleted": (lambda out: _parquet(out).unlink(), "is missing"),
    "truncated, manifest deleted": (lambda out: (_truncate(out), (out / ds.MANIFEST).unlink()),
                                    "is damaged: its sha256 differs"),
    "flipped, manifest garbage": (lambda out: (_flip(out), (out / ds.MANIFEST).write_bytes(b"\x00{not json")),
                                  "is damaged: its sha256 differs"),
}


@pytest.mark.parametrize("damage", DAMAGE)
def test_rerun_regenerates_a_damaged_shard_to_the_undamaged_content(reference, tmp_path, damage):
    out = _copy(reference, tmp_path)
    apply, problem = DAMAGE[damage]
    apply(out)
    proc = _cli("generate", *ARGS, "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert f"WARNING games.pmp.dataset: shard {_parquet(out)} {problem}" in proc.stderr, proc.stderr
    assert "regenerating it" in proc.stderr and "generating 1 of 3 shards" in proc.stderr, proc.stderr
    expected = json.loads((reference / ds.MANIFEST).read_text())
    manifest = json.loads((out / ds.MANIFEST).read_text())
    assert manifest["content_hash"] == expected["content_hash"]
    assert _parquet(out).read_bytes() == _parquet(reference).read_bytes()
    ds.load_dataset(out)  # whole again


def test_a_garbage_sidecar_is_regenerated(reference, tmp_path):
    out = _copy(reference, tmp_path)
    side = ds.shard_paths(out, SHARD)[1]
    side.write_text("{half a sidecar")
    proc = _cli("generate", *ARGS, "--out", out)
    assert proc.returncode == 0 and f"shard {side} is not a readable shard sidecar; regenerating it" in proc.stderr
    assert json.loads((out / ds.MANIFEST).read_text())["content_hash"] == \
        json.loads((reference / ds.MANIFEST).read_text())["content_hash"]


@pytest.mark.parametrize("damage", ["truncated", "bytes flipped", "parquet deleted"])
def test_loading_a_damaged_dataset_names_the_shard(reference, tmp_path, damage):
    from datamodules.trajectories import load_ground_truth
    from evaluation.testset import load_test_set
    from games.registry import make_game

    out = _copy(reference, tmp_path)
    apply, problem = DAMAGE[damage]
    apply(out)
    for load, field in ((lambda: ds.load_dataset(out), "dataset"),
                        (lambda: load_ground_truth(out, make_game("intersection")), "data.dataset"),
                        (lambda: load_ground_truth(out, make_game("intersection"), "data.validation_dataset"),
                         "data.validation_dataset"),
                        (lambda: load_test_set(out), "test")):
        with pytest.raises(ValueError) as error:
            load()
        assert str(error.value).startswith(f"{field}: shard {_parquet(out)} {problem}"), str(error.value)
        assert "nashlab generate" in str(error.value) and "\n" not in str(error.value)


def test_a_garbage_manifest_is_named_on_load(reference, tmp_path):
    out = _copy(reference, tmp_path)
    (out / ds.MANIFEST).write_bytes(b"\x89\x00 not a manifest")
    with pytest.raises(ValueError, match=rf"^dataset: {out / ds.MANIFEST} is not a readable manifest; rerun"):
        ds.load_dataset(out)


@pytest.mark.parametrize("old_format", [False, True])
def test_a_shard_of_another_dataset_is_refused_on_load_and_regenerated(reference, tmp_path, old_format):
    """Each shard is whole and matches its sidecar, but shard 1 was swapped for another dataset's shard 1."""
    out = _copy(reference, tmp_path)
    other = tmp_path / "other"
    assert main(["generate", *_args(4), "--out", str(other)]) == 0
    for src, dst in zip(ds.shard_paths(other, SHARD), ds.shard_paths(out, SHARD)):
        shutil.copy(src, dst)
    if old_format:  # no fingerprint to tell: the starts it solved still do
        _old_format(out)
    with pytest.raises(ValueError, match=rf"^dataset: shard {_parquet(out)} does not hold the content manifest.json"):
        ds.load_dataset(out)
    proc = _cli("generate", *ARGS, "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert f"shard {_parquet(out)} holds another configuration's starts; regenerating it" in proc.stderr
    assert ds.load_dataset(out)[0]["content_hash"] == json.loads((reference / ds.MANIFEST).read_text())["content_hash"]


def _old_format(out: Path) -> None:
    """Sidecars as nashlab wrote them before it recorded the parquet's sha256 and row count."""
    for side in (out / "shards").glob("shard-*.json"):
        sidecar = json.loads(side.read_text())
        for key in ("file_sha256", "rows", "fingerprint"):
            sidecar.pop(key)
        side.write_text(json.dumps(sidecar))


def test_an_old_dataset_is_verified_by_its_content(reference, tmp_path):
    out = _copy(reference, tmp_path)
    _old_format(out)
    manifest, frame = ds.load_dataset(out)  # readable and its content hashes match: accepted
    assert manifest["content_hash"] == json.loads((reference / ds.MANIFEST).read_text())["content_hash"]
    proc = _cli("generate", *ARGS, "--out", out)  # nothing to redo
    assert proc.returncode == 0 and "generating" not in proc.stderr and "WARNING" not in proc.stderr, proc.stderr

    # one trajectory dropped, rewritten as a valid parquet file: only the content hash can tell
    path = _parquet(out)
    shard = pd.read_parquet(path)
    shard[shard["traj_id"] != shard["traj_id"].iloc[0]].to_parquet(path, index=False)
    with pytest.raises(ValueError, match=rf"^dataset: shard {path} does not hold the content its sidecar"):
        ds.load_dataset(out)
    _truncate(out)
    with pytest.raises(ValueError, match=rf"^dataset: shard {path} is not a readable parquet file"):
        ds.load_dataset(out)
    proc = _cli("generate", *ARGS, "--out", out)
    assert proc.returncode == 0 and f"shard {path} is not a readable parquet file" in proc.stderr, proc.stderr
    assert ds.load_dataset(out)[0]["content_hash"] == manifest["content_hash"]


@pytest.mark.slow
def test_train_on_a_damaged_dataset_is_one_line_exit_2(reference, tmp_path):
    out = _copy(reference, tmp_path)
    _truncate(out)
    proc = _cli("train", "intersection/hl-reference", "--data", out, "--workdir", tmp_path / "work", "--set",
                "trainer.max_steps=6", "method.supervised_steps=3", "data.time_window={start_step: 3, growth_steps: 2}")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith(
        f"nashlab train: error: data.dataset: shard {_parquet(out)} is damaged"), proc.stderr


class _ZeroValue(torch.nn.Module):
    def forward(self, t: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return torch.zeros(x.shape[0], 2, dtype=x.dtype) + 0.0 * x[:, :2] + 0.0 * t[:, None]


@pytest.mark.slow
def test_evaluate_on_a_damaged_test_set_is_one_line_exit_2(reference, tmp_path):
    out = _copy(reference, tmp_path)
    _flip(out)
    model = tmp_path / "model.pt"
    with warnings.catch_warnings():  # TorchScript is deprecated upstream but is the interchange format
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.jit.save(torch.jit.script(_ZeroValue()), str(model))  # a foreign model: it records no identity
    proc = _cli("evaluate", "--model", model, "--test", out, "--game", "intersection", "--types", "a,a",
                "--workdir", tmp_path / "work", "--no-figure", "--no-log")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith(
        f"nashlab evaluate: error: test: shard {_parquet(out)} is damaged"), proc.stderr


@pytest.mark.parametrize("damage", ["deleted", "garbled"])
def test_a_lost_config_json_resumes_only_the_same_configuration(reference, tmp_path, damage):
    out = _copy(reference, tmp_path)
    if damage == "deleted":
        (out / "config.json").unlink()
    else:
        (out / "config.json").write_bytes(b'{"fingerprint": "05')
    (out / ds.MANIFEST).unlink()
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    proc = _cli("generate", *_args(4), "--out", out)  # another configuration
    assert proc.returncode == 2 and proc.stderr.startswith(f"nashlab generate: error: out: {out} holds shards but no "
                                                           "readable config.json"), proc.stderr
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    proc = _cli("generate", *ARGS, "--out", out)  # its own configuration: every shard is reused
    assert proc.returncode == 0 and "generating" not in proc.stderr, proc.stderr
    assert (out / ds.MANIFEST).read_bytes() == (reference / ds.MANIFEST).read_bytes()


def test_temporary_files_of_a_killed_run_never_block_or_count(tmp_path):
    out = tmp_path / "ds"
    out.mkdir()
    # a run killed while writing its config.json leaves only this; the directory is still ours to use
    (out / "config.json.tmp-4242").write_bytes(b'{"fingerp')
    assert main(["generate", "intersection", "--n", "2", "--seed", "1", "--out", str(out), "--no-progress"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["config.json", "manifest.json", "shards"]
