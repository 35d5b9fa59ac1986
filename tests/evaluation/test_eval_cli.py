"""`nashlab evaluate` on files: bad input exits 2 with a one-line message naming the field; starts CSVs."""

from __future__ import annotations

import json
import re

import numpy as np
import pandas as pd
import pytest
from eval_helpers import identity, save_model, tiny_model

from games.registry import make_game
from service.cli import main


@pytest.fixture
def case1():
    return make_game("intersection")


def _evaluate(*args) -> list[str]:
    return ["evaluate", *map(str, args), "--no-figure"]


def _error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert err and err[-1].startswith("nashlab evaluate: error: "), err
    return err[-1]


def test_model_file_with_metadata_evaluates(case1, real_test_set, tmp_path, capsys):
    model = save_model(tiny_model(case1), tmp_path / "m.pt", identity())
    out = tmp_path / "out"
    assert main(_evaluate("--model", model, "--test", real_test_set, "--out", out, "--workdir", tmp_path)) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["model"]["method"] == "SL" and summary["test"]["n"] == 3
    assert summary["disjointness"]["unverified"] == ["the model records no training data"]
    assert summary["rates"]["avoidable_collision"]["n"] == 3
    assert "avoidable collisions:" in capsys.readouterr().out


@pytest.mark.parametrize("make, field", [
    (lambda tmp, g: tmp / "missing.pt", "model: "),
    (lambda tmp, g: save_model(tiny_model(make_game("narrow_road")), tmp / "m9.pt"), "state dimension: "),
    (lambda tmp, g: save_model(tiny_model(g), tmp / "nr.pt", identity("narrow_road", None)), "game: "),
    (lambda tmp, g: save_model(tiny_model(g), tmp / "ana.pt", identity(types="a,na")),
     "types: "),
    (lambda tmp, g: (tmp / "junk.pt").write_text("not a model") and tmp / "junk.pt", "model: "),
])
def test_bad_input_exits_2_naming_the_field(make, field, case1, real_test_set, tmp_path, capsys):
    model = make(tmp_path, case1)
    assert main(_evaluate("--model", model, "--test", real_test_set, "--workdir", tmp_path)) == 2
    assert _error(capsys).startswith(f"nashlab evaluate: error: {field}")


def test_game_and_types_flags_never_override_what_a_model_records(case1, real_test_set, tmp_path, capsys):
    model = save_model(tiny_model(case1), tmp_path / "m.pt", identity())
    assert main(_evaluate("--model", model, "--test", real_test_set, "--types", "na,na", "--workdir", tmp_path)) == 2
    assert _error(capsys).startswith("nashlab evaluate: error: types: ")
    assert main(_evaluate("--model", model, "--test", real_test_set, "--types", "a,a", "--game", "intersection",
                          "--workdir", tmp_path)) == 0  # agreeing flags are harmless


def test_missing_test_set_exits_2(case1, tmp_path, capsys):
    model = save_model(tiny_model(case1), tmp_path / "m.pt")
    assert main(_evaluate("--model", model, "--test", tmp_path / "nowhere", "--workdir", tmp_path)) == 2
    assert "error: test: " in _error(capsys)


def test_test_set_sharing_training_starts_is_refused_unless_forced(case1, real_test_set, tmp_path, capsys):
    model = save_model(tiny_model(case1), tmp_path / "m.pt", identity(training=[(real_test_set, "")]))
    assert main(_evaluate("--model", model, "--test", real_test_set, "--workdir", tmp_path)) == 2
    assert "error: test: 3 of 3 test starts are in the model's training data" in _error(capsys)
    out = tmp_path / "forced"
    assert main(_evaluate("--model", model, "--test", real_test_set, "--out", out, "--workdir", tmp_path,
                          "--force")) == 0
    assert json.loads((out / "summary.json").read_text())["disjointness"]["forced"] is True


def test_initial_states_csv(case1, tmp_path, capsys):
    starts = case1.sample("gt", 4, np.random.default_rng(3))
    csv = tmp_path / "starts.csv"
    pd.DataFrame(starts, columns=case1.state_names).to_csv(csv, index=False)
    bare = save_model(tiny_model(case1), tmp_path / "bare.pt")
    assert main(_evaluate("--model", bare, "--initial-states", csv, "--workdir", tmp_path)) == 2
    assert "error: game: " in _error(capsys)
    out = tmp_path / "out"
    assert main(_evaluate("--model", bare, "--initial-states", csv, "--game", "intersection", "--types", "a,a",
                          "--out", out, "--workdir", tmp_path, "--integrator", "rk4", "--threads", "1")) == 0
    table = pd.read_csv(out / "trajectories.csv")
    np.testing.assert_allclose(table[list(case1.state_names)].to_numpy(), starts)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["rates"]["avoidable_collision"] is None and summary["errors"] is None
    assert summary["settings"]["integrator"] == "rk4" and summary["test"]["label"] == "initial_states"
    pd.DataFrame(starts[:, :3], columns=case1.state_names[:3]).to_csv(csv, index=False)
    assert main(_evaluate("--model", bare, "--initial-states", csv, "--game", "intersection",
                          "--workdir", tmp_path)) == 2
    assert "error: initial-states: " in _error(capsys)


def test_several_models_on_several_test_sets(case1, real_test_set, tmp_path, capsys):
    from eval_helpers import write_dataset

    game = make_game("intersection", types=("a", "na"))
    t = np.linspace(0.0, 3.0, 151)
    x = np.repeat(game.sample("gt", 2, np.random.default_rng(9))[:, None, :], 151, axis=1)
    write_dataset(tmp_path / "test_a_na", game, t, x, np.zeros((2, 151, 2)), [np.zeros((2, 151, 1))] * 2)
    m_aa = save_model(tiny_model(case1), tmp_path / "m_aa.pt", identity())
    m_ana = save_model(tiny_model(case1, seed=1), tmp_path / "m_ana.pt", identity(types="a,na"))
    out = tmp_path / "out"
    assert main(_evaluate("--model", m_aa, m_ana, "--test", real_test_set, tmp_path / "test_a_na", "--out", out,
                          "--workdir", tmp_path)) == 0
    aa_hash = json.loads((real_test_set / "manifest.json").read_text())["content_hash"][:12]
    ana_hash = json.loads((tmp_path / "test_a_na" / "manifest.json").read_text())["content_hash"][:12]
    names = sorted(p.name for p in out.iterdir())  # MODEL-SHA8-LABEL-TESTHASH
    assert len(names) == 2 and re.fullmatch(rf"m_aa-[0-9a-f]{{8}}-gt-{aa_hash}", names[0]), names
    assert re.fullmatch(rf"m_ana-[0-9a-f]{{8}}-gt-{ana_hash}", names[1]), names
    assert json.loads((out / names[1] / "summary.json").read_text())["test"]["types"] == ["a", "na"]
    assert json.loads((out / names[0] / "summary.json").read_text())["test"]["n"] == 3
    m_nana = save_model(tiny_model(case1), tmp_path / "m_nana.pt", identity(types="na,na"))
    assert main(_evaluate("--model", m_aa, m_nana, "--test", real_test_set, tmp_path / "test_a_na",
                          "--workdir", tmp_path)) == 2
    assert "error: types: the model was trained for types na,na" in _error(capsys)
