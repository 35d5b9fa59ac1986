"""Nothing a user produced is overwritten: evaluations are named by model and test set (content hash), in
files and in MLflow; `--out` refuses foreign files; `report` refuses a missing store before creating anything."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from eval_helpers import identity, save_model, tiny_model, write_dataset

from games.registry import make_game
from service.cli import main


def _error(capsys, command: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    prefix = f"nashlab {command}: error: "
    assert err and err[-1].startswith(prefix), err
    return err[-1][len(prefix):]


def _content_hash(dataset) -> str:
    return json.loads((dataset / "manifest.json").read_text())["content_hash"]


@pytest.fixture
def second_gt_set(tmp_path):
    """Another Case-1 (a,a) test set of the same domain (gt), other starts."""
    game = make_game("intersection")
    t = np.linspace(0.0, 3.0, 151)
    x = np.repeat(game.sample("gt", 2, np.random.default_rng(21))[:, None, :], 151, axis=1)
    write_dataset(tmp_path / "t2", game, t, x, np.zeros((2, 151, 2)), [np.zeros((2, 151, 1))] * 2, seed=21)
    return tmp_path / "t2"


@pytest.fixture
def run_id(tracking_uri, tmp_path):
    """A training run as `nashlab train` records it: identity tags and model/value_model.pt."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=tracking_uri)
    exp = client.create_experiment("nashlab", artifact_location=(tmp_path / "artifacts").as_uri())
    run = client.create_run(exp, tags=identity(method="hybrid", boundary_norm="l1").to_tags())
    (tmp_path / "model").mkdir()
    path = save_model(tiny_model(make_game("intersection")), tmp_path / "model" / "value_model.pt", identity())
    client.log_artifact(run.info.run_id, str(path), artifact_path="model")
    client.set_terminated(run.info.run_id)
    return run.info.run_id


def test_two_test_sets_of_one_domain_keep_both_results(run_id, tracking_uri, real_test_set, second_gt_set, tmp_path,
                                                       capsys):
    from mlflow.tracking import MlflowClient

    workdir = tmp_path / "wd"
    for test in (real_test_set, second_gt_set):
        assert main(["evaluate", "--model", run_id, "--test", str(test), "--tracking-uri", tracking_uri,
                     "--workdir", str(workdir), "--no-figure"]) == 0
    capsys.readouterr()
    keys = [f"gt-{_content_hash(real_test_set)[:12]}", f"gt-{_content_hash(second_gt_set)[:12]}"]
    for key, test, n in zip(keys, (real_test_set, second_gt_set), (3, 2)):
        summary = json.loads((workdir / "evaluations" / f"{run_id}-{key}" / "summary.json").read_text())
        assert summary["test"]["content_hash"] == _content_hash(test) and summary["test"]["n"] == n
    client = MlflowClient(tracking_uri=tracking_uri)
    run = client.get_run(run_id)
    assert [run.data.metrics[f"eval/{key}/n_starts"] for key in keys] == [3, 2]
    for key in keys:
        assert run.data.tags[f"eval/{key}/label"] == "gt"
        assert {f.path for f in client.list_artifacts(run_id, f"evaluation/{key}")} >= {
            f"evaluation/{key}/summary.json", f"evaluation/{key}/rollout.npz"}

    # the report reads both (two records of the domain gt) and never writes into a user's directory
    users = tmp_path / "mine"
    users.mkdir()
    (users / "notes.txt").write_text("keep me")
    report = ["report", "--tracking-uri", tracking_uri, "--workdir", str(workdir), "--no-figures", "--no-log",
              "--no-belief"]
    assert main([*report, "--out", str(users)]) == 2
    assert _error(capsys, "report").startswith(f"--out: {users} holds notes.txt, not an earlier nashlab report")
    assert sorted(p.name for p in users.iterdir()) == ["notes.txt"] and (users / "notes.txt").read_text() == "keep me"
    fresh = tmp_path / "report"
    assert main([*report, "--out", str(fresh)]) == 0
    assert "| 2 |" in (fresh / "table1.md").read_text()  # one cell, both evaluations
    assert main([*report, "--out", str(fresh)]) == 0  # an earlier report is replaced
    capsys.readouterr()


def test_two_exported_value_models_write_two_directories(real_test_set, tmp_path, capsys):
    game = make_game("intersection")
    for k, name in enumerate(("run_a", "run_b")):
        (tmp_path / name).mkdir()
        save_model(tiny_model(game, seed=k), tmp_path / name / "value_model.pt", identity(seed=k))
        assert main(["evaluate", "--model", str(tmp_path / name / "value_model.pt"), "--test", str(real_test_set),
                     "--workdir", str(tmp_path), "--no-figure"]) == 0
    capsys.readouterr()
    written = sorted((tmp_path / "evaluations").iterdir())
    assert len(written) == 2 and all(p.name.startswith("value_model-") for p in written)
    sources = {json.loads((p / "summary.json").read_text())["model"]["source"] for p in written}
    assert sources == {str(tmp_path / "run_a" / "value_model.pt"), str(tmp_path / "run_b" / "value_model.pt")}


def test_out_never_overwrites_a_users_files(real_test_set, second_gt_set, tmp_path, capsys):
    model = save_model(tiny_model(make_game("intersection")), tmp_path / "m.pt", identity())
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text('{"mine": true}')
    argv = ["evaluate", "--model", str(model), "--workdir", str(tmp_path), "--no-figure", "--out", str(out)]
    assert main([*argv, "--test", str(real_test_set)]) == 2
    assert _error(capsys, "evaluate").startswith(f"--out: {out} holds summary.json, not an earlier evaluation of m-")
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]
    assert (out / "summary.json").read_text() == '{"mine": true}'

    (out / "summary.json").unlink()
    assert main([*argv, "--test", str(real_test_set)]) == 0  # an empty directory
    first = (out / "trajectories.csv").read_bytes()
    assert main([*argv, "--test", str(real_test_set)]) == 0  # the same evaluation again replaces its own files
    assert (out / "trajectories.csv").read_bytes() == first
    assert main([*argv, "--test", str(second_gt_set)]) == 2  # another test set's results would be lost
    assert _error(capsys, "evaluate").startswith(f"--out: {out} holds ")
    assert json.loads((out / "summary.json").read_text())["test"]["content_hash"] == _content_hash(real_test_set)


@pytest.mark.parametrize("how", ["missing workdir", "empty workdir", "missing sqlite store"])
def test_report_on_a_missing_store_creates_nothing(how, tmp_path, capsys):
    target = tmp_path / "nowhere"
    if how == "empty workdir":
        target.mkdir()
    argv = ["report", "--tracking-uri", f"sqlite:///{target / 'mlflow.db'}", "--out", str(tmp_path / "r")] \
        if how == "missing sqlite store" else ["report", "--workdir", str(target)]
    assert main(argv) == 2
    field = "--tracking-uri" if how == "missing sqlite store" else "--workdir"
    assert _error(capsys, "report").startswith(f"{field}: no MLflow store at {target / 'mlflow.db'}")
    assert sorted(p.name for p in tmp_path.rglob("*")) == (["nowhere"] if how == "empty workdir" else [])


def test_report_on_a_run_not_yet_evaluated_says_how_to_evaluate_it(run_id, tracking_uri, tmp_path, capsys):
    workdir = tmp_path / "wd"
    workdir.mkdir()
    shutil.copy(tracking_uri.removeprefix("sqlite:///"), workdir / "mlflow.db")
    assert main(["report", "--workdir", str(workdir), "--run", run_id]) == 2
    assert _error(capsys, "report") == (f"--run: run {run_id} exists but has not been evaluated; run "
                                        f"`nashlab evaluate --model {run_id} --test DIR` first")
    assert main(["report", "--workdir", str(workdir)]) == 2
    assert _error(capsys, "report").startswith("--workdir: no run in ")
    assert sorted(p.name for p in workdir.iterdir()) == ["mlflow.db"]  # no report/ directory
