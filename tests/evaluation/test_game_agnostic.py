"""A game added in one file gets every metric, table and figure: a tiny game defined here, registered the way a
new game is (one line in games.registry), evaluated and reported end to end through the CLI."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
import pandas as pd
import pytest
from eval_helpers import ZeroValue, identity, save_model, scripted, tiny_model, write_dataset

from evaluation import metrics as M
from evaluation.models import LoadedModel, ModelInfo
from evaluation.pipeline import evaluate, write_outputs
from evaluation.testset import TestSet
from games import ops
from games.base import Box, DifferentialGame
from games.registry import GAMES
from service.cli import main


@dataclass(frozen=True)
class Corridor(DifferentialGame):
    """Two walkers on one line: ``x = (y1, y2)``, ``y_i' = u_i``, ``u_i in [-2, 2]``, running loss
    ``u_i^2 + b sig(-gamma (|y1 - y2| - eta))``, terminal loss ``y_i^2``. Its collision set is given only as the
    separation ``|y1 - y2| - eta`` (``collides`` is the base class's ``separation <= 0``), with an exact segment
    test (the smallest ``|y1 - y2|`` on the segment)."""

    eta: float = 0.5
    b: float = 10.0
    horizon: float = 1.0
    gamma: float = 5.0

    name = "corridor"
    state_names = ("y1", "y2")
    player_dims = (1, 1)
    control_names = (("u1",), ("u2",))
    control_lower = ((-2.0,), (-2.0,))
    control_upper = ((2.0,), (2.0,))
    effort_weights = ((1.0,), (1.0,))
    driven_states = ((0,), (0,))
    domains = {"gt": Box((-3.0, 1.0), (-2.0, 3.0))}

    def constants(self) -> dict:
        return {"game": self.name, **{f.name: getattr(self, f.name) for f in fields(self)}}

    def drift(self, x):
        return x * 0

    def drift_jacobian(self, x):
        return np.zeros(x.shape[:-1] + (2, 2))

    def drift_curvature(self, x, p):
        return np.zeros(x.shape[:-1] + (2, 2))

    def state_cost(self, x, gamma=None):
        q = self.b * ops.sigmoid(-self._gamma(gamma) * (abs(x[..., 0] - x[..., 1]) - self.eta))
        return ops.stack([q, q], axis=-1)

    def state_cost_derivatives(self, x, gamma=None):
        g, r = self._gamma(gamma), x[..., 0] - x[..., 1]
        s = ops.sigmoid(-g * (np.abs(r) - self.eta))
        ds, dds = -g * s * (1 - s), g**2 * s * (1 - s) * (1 - 2 * s)
        grad = self.b * (ds * np.sign(r))[..., None] * np.array([1.0, -1.0])
        hess = self.b * dds[..., None, None] * np.array([[1.0, -1.0], [-1.0, 1.0]])
        return np.stack([grad, grad], axis=-2), np.stack([hess, hess], axis=-3)

    def terminal_loss(self, x):
        return x**2

    def terminal_derivatives(self, x):
        grad, hess = np.zeros(x.shape[:-1] + (2, 2)), np.zeros(x.shape[:-1] + (2, 2, 2))
        for i in (0, 1):
            grad[..., i, i], hess[..., i, i, i] = 2 * x[..., i], 2.0
        return grad, hess

    def separation(self, x):
        return np.abs(np.asarray(x, dtype=float)[..., 0] - np.asarray(x, dtype=float)[..., 1]) - self.eta

    def segment_collides(self, a, b, substeps=32):
        r0, r1 = a[..., 0] - a[..., 1], b[..., 0] - b[..., 1]
        nearest = np.where(np.sign(r0) != np.sign(r1), 0.0, np.minimum(np.abs(r0), np.abs(r1)))
        return nearest <= self.eta


@dataclass(frozen=True)
class CorridorPlane(Corridor):
    """The same game drawn as trajectories in the ``(y1, y2)`` plane, one box of its collision band drawn."""

    name = "corridor_plane"
    projection = (0, 1)

    def collision_boxes(self):
        return [((-self.eta, self.eta), (-self.eta, self.eta), "collision")]


def test_the_metrics_are_the_games_own():
    game = Corridor()
    x = np.array([[[-2.0, 2.0], [-1.0, 1.0], [0.0, 0.3]]])  # [1, 3, 2]: the last sample collides
    np.testing.assert_allclose(M.separation(game, x), [[3.5, 1.5, -0.2]])
    assert M.collided_sampled(game, x).tolist() == [True]
    # one step from r = -100 to r = 103: the walkers pass through each other between the samples; the base
    # class's 32 sub-steps land at r = 1.5 and -4.8 and miss it, the game's exact segment test does not
    jump = np.array([[[-50.0, 50.0], [51.5, -51.5]]])
    assert not DifferentialGame.segment_collides(game, jump[:, 0], jump[:, 1])[0]
    assert M.collided_continuous(game, jump).tolist() == [True]
    assert not M.collided_sampled(game, jump)[0]


def test_a_game_must_state_its_collision_set():
    with pytest.raises(TypeError, match="collides.*separation"):
        type("NoCollisionSet", (Corridor,), {"collides": DifferentialGame.collides,
                                              "separation": DifferentialGame.separation})


def test_a_projection_game_gets_the_trajectory_figure(tmp_path):
    game = CorridorPlane()
    starts = np.array([[-2.5, 2.0], [-2.0, 1.5]])
    test = TestSet(game=game, label="gt", starts=starts, traj_id=np.arange(2))
    model = LoadedModel(tiny_model(game), ModelInfo(source="tiny", kind="torchscript"), tmp_path)
    result = evaluate(model, test)
    paths = write_outputs(result, tmp_path / "out", game)
    assert (tmp_path / "out" / "trajectories.png") in paths
    assert (tmp_path / "out" / "trajectories.png").stat().st_size > 1000


@pytest.fixture
def corridor(monkeypatch):
    """The tiny game registered as a new game is: one entry in games.registry.GAMES."""
    monkeypatch.setitem(GAMES, Corridor.name, Corridor)
    return Corridor()


def test_a_new_game_gets_every_metric_table_and_figure(corridor, tracking_uri, tmp_path, capsys):
    from mlflow.tracking import MlflowClient

    game = corridor
    # ground truth by hand: walkers standing still (zero controls, value -1); start 1 starts inside the collision set
    t = np.linspace(0.0, 1.0, 51)
    starts = np.array([[-2.5, 2.0], [0.0, 0.3], [-2.0, 1.5]])
    gt_x = np.repeat(starts[:, None, :], len(t), axis=1)
    write_dataset(tmp_path / "gt", game, t, gt_x, np.full((3, len(t), 2), -1.0), [np.zeros((3, len(t), 1))] * 2)

    client = MlflowClient(tracking_uri=tracking_uri)
    exp = client.create_experiment("corridor", artifact_location=(tmp_path / "artifacts").as_uri())
    ident = identity(game="corridor", types=None, method="hybrid")
    run = client.create_run(exp, tags=ident.to_tags(), run_name="hybrid-0")
    (tmp_path / "model").mkdir()
    path = save_model(scripted(ZeroValue()), tmp_path / "model" / "value_model.pt", ident)
    client.log_artifact(run.info.run_id, str(path))
    client.set_terminated(run.info.run_id)

    workdir = tmp_path / "wd"
    rc = main(["evaluate", "--model", run.info.run_id, "--test", str(tmp_path / "gt"), "--tracking-uri", tracking_uri,
               "--workdir", str(workdir)])
    assert rc == 0, capsys.readouterr().err
    (evaluation,) = (workdir / "evaluations").iterdir()
    table = pd.read_csv(evaluation / "trajectories.csv")
    # a zero model stands still: the separations are the starts' |y1 - y2| - eta, finite
    np.testing.assert_allclose(table["min_separation"], [4.0, -0.2, 3.0], atol=1e-6)
    assert table["collided"].tolist() == [False, True, False] and table["avoidable"].tolist() == [0, 0, 0]
    assert (evaluation / "distance.png").stat().st_size > 1000
    metrics = client.get_run(run.info.run_id).data.metrics
    key = next(k for k in metrics if k.endswith("/min_separation"))
    assert metrics[key] == pytest.approx(-0.2) and math.isfinite(metrics[key.replace("min_separation", "value_mae")])

    out = tmp_path / "report"
    assert main(["report", "--tracking-uri", tracking_uri, "--out", str(out), "--workdir", str(workdir),
                 "--no-log"]) == 0, capsys.readouterr().err
    numbers = pd.read_csv(out / "table_corridor.csv")
    assert numbers[["domain", "method", "collision_count", "collision_n"]].values.tolist() == [["gt", "HL", 1, 3]]
    assert numbers["value_mae"].iloc[0] == pytest.approx(1.0)  # |-1 - 0| everywhere
    md = (out / "table_corridor.md").read_text()
    assert "on the corridor game" in md and "| X_GT | (-) | HL |" in md
    assert not any((out / f"table{k}.md").exists() for k in (1, 2, 3, 4))  # the paper's tables stay the paper's
    assert {"distance_corridor_gt.png", "value_curves_corridor_-.png"} <= {p.name for p in out.glob("*.png")}
    assert "table_corridor" in (out / "report.md").read_text()
