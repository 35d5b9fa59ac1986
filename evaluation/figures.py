"""The paper's figures (PNG) from closed-loop arrays, value models and MLflow metric histories.

Figures (PNG), for games with a ``projection``: ``trajectories_<prefix><types>_<label>.png`` (Figures 3-4:
projections on the game's two state components (Case 1: ``(d1, d2)``) coloured by player 1's actual value,
ground truth first, trajectories whose ground truth collides removed, the game's ``collision_boxes`` (Case 1:
the collision box solid grey, non-aggressive players' windows hollow, magenta player 1, blue player 2), the
start domain dashed red, red dots at starts with avoidable collisions); for the others
``distance_<prefix><types>_<label>.png`` (Figure 6: the game's ``clearance`` over time, Case 2's centre
distance, with its threshold dashed red); ``<prefix>`` is the game's ``figure_prefix`` (empty for the
paper's games, ``<name>_`` by default) and ``<types>_`` is left out for games without types;
``value_curves_<game>_<types>.png``
(each method's ``V_1(0, x)`` along the first state component, the others at the centre of ``X_GT``);
``training_value_mae.png`` and ``hardening.png`` (validation value error over steps for every run, and
for value-hardening runs the penalty shape ``gamma`` with the validation error over steps).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from configs.identity import RunIdentity


# --------------------------------------------------------------------------- figures
def _figure(ncols: int, nrows: int = 1, width: float = 3.2, height: float = 3.0):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width * ncols, height * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


_BOX_STYLES = {"collision": {"color": "0.6", "alpha": 0.8, "zorder": 1},
               "player1": {"fill": False, "edgecolor": "magenta", "lw": 1.2, "zorder": 3},
               "player2": {"fill": False, "edgecolor": "blue", "lw": 1.2, "zorder": 3}}


def _draw_boxes(ax, game) -> None:
    from matplotlib.patches import Rectangle

    for (lo_a, hi_a), (lo_b, hi_b), role in game.collision_boxes():
        ax.add_patch(Rectangle((lo_a, lo_b), hi_a - lo_a, hi_b - lo_b, **_BOX_STYLES[role]))


def _projection_limits(game, k: int) -> tuple[float, float]:
    """The range of state component ``k`` over every domain of the game (the figure's axis)."""
    return min(b.lower[k] for b in game.domains.values()), max(b.upper[k] for b in game.domains.values())


def trajectory_panels(game, panels: list[tuple[str, dict]], path: Path, domain=None) -> Path:
    """Figures 3-4: ``panels`` = ``[(title, arrays)]`` with ``x[N, T, n]``, ``value[N, T, 2]`` and optionally
    ``avoidable[N]`` and ``gt_collided[N]`` (trajectories whose ground truth collides are left out)."""
    from matplotlib.collections import LineCollection
    from matplotlib.colors import Normalize
    from matplotlib.patches import Rectangle

    if game.projection is None:
        raise ValueError(f"game: {game.name} has no projection for a trajectory figure; use distance_panels")
    i, j = game.projection
    keep = [None] * len(panels)
    values = []
    for k, (_, a) in enumerate(panels):
        mask = ~np.asarray(a.get("gt_collided", np.zeros(len(a["x"]), bool)), dtype=bool)
        keep[k] = mask
        values.append(np.asarray(a["value"])[mask][..., 0].ravel())
    allv = np.concatenate([v for v in values if v.size]) if any(v.size for v in values) else np.array([0.0, 1.0])
    norm = Normalize(vmin=float(np.percentile(allv, 1)), vmax=float(allv.max()))
    fig, axes = _figure(len(panels))
    mappable = None
    for ax, (title, a), mask in zip(axes[0], panels, keep):
        x, v = np.asarray(a["x"])[mask], np.asarray(a["value"])[mask][..., 0]
        _draw_boxes(ax, game)
        if domain is not None:
            ax.add_patch(Rectangle((domain.lower[i], domain.lower[j]), domain.upper[i] - domain.lower[i],
                                   domain.upper[j] - domain.lower[j], fill=False, edgecolor="red", ls="--", lw=1))
        if len(x):
            seg = np.stack([x[:, :-1][..., [i, j]], x[:, 1:][..., [i, j]]], axis=2).reshape(-1, 2, 2)
            lc = LineCollection(seg, cmap="viridis", norm=norm, linewidths=0.6, zorder=2)
            lc.set_array(v[:, :-1].ravel())
            mappable = ax.add_collection(lc)
        avoid = np.asarray(a.get("avoidable", np.zeros(len(a["x"]))), dtype=float)[mask]
        hits = np.nan_to_num(avoid) > 0
        if hits.any():
            ax.scatter(x[hits, 0, i], x[hits, 0, j], s=10, c="red", zorder=4)
        ax.set_xlim(*_projection_limits(game, i))
        ax.set_ylim(*_projection_limits(game, j))
        ax.set_aspect("equal")
        ax.set_xlabel(game.state_names[i])
        ax.set_ylabel(game.state_names[j])
        ax.set_title(title, fontsize=9)
    if mappable is not None:
        fig.colorbar(mappable, ax=axes[0].tolist(), label="V1 (actual)", shrink=0.8)
    fig.savefig(path, dpi=120)
    return path


def distance_panels(game, panels: list[tuple[str, dict]], path: Path) -> Path:
    """Figure 6: the game's clearance over time per panel (``game.clearance``: the narrow road's centre
    distance, by default the separation), the collision threshold dashed red."""
    fig, axes = _figure(len(panels))
    for ax, (title, a) in zip(axes[0], panels):
        t = np.asarray(a.get("t", np.arange(np.asarray(a["x"]).shape[1])))
        values, threshold, label = game.clearance(np.asarray(a["x"], dtype=float))
        ax.plot(t, np.asarray(values).T, lw=0.5, alpha=0.4, color="tab:blue")
        ax.axhline(threshold, color="red", ls="--", lw=1)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(label)
        ax.set_title(title, fontsize=9)
    fig.savefig(path, dpi=120)
    return path


def single_model_figure(game, arrays: dict, title: str, out: Path, domain=None) -> Path | None:
    """The one-model figure ``nashlab evaluate`` writes (ground truth first when present)."""
    panels = []
    if "gt_x" in arrays:
        panels.append(("ground truth", {"x": arrays["gt_x"], "value": arrays["gt_value"], "t": arrays["gt_t"],
                                        "gt_collided": arrays["gt_collided"]}))
    model = {"x": arrays["x"], "value": arrays["value"], "t": arrays["t"], "avoidable": arrays.get("avoidable")}
    if "gt_collided" in arrays:
        model["gt_collided"] = arrays["gt_collided"]
    panels.append((title, model))
    if game.projection is not None:
        return trajectory_panels(game, panels, Path(out) / "trajectories.png", domain)
    return distance_panels(game, panels, Path(out) / "distance.png")


def value_curve_figure(game, models: dict, path: Path, points: int = 200) -> Path:
    """``V_1(0, x)`` of each model along the first state component, the others at the centre of X_GT."""
    import torch

    from evaluation.closed_loop import model_dtype

    box = game.domain("gt")
    ranges = [game.domain(d) for d in game.domains if d != "hj"]
    lo = min(b.lower[0] for b in ranges)
    hi = max(b.upper[0] for b in ranges)
    centre = (np.asarray(box.lower) + np.asarray(box.upper)) / 2
    xs = np.repeat(centre[None], points, 0)
    xs[:, 0] = np.linspace(lo, hi, points)
    fig, axes = _figure(1, width=5, height=3.5)
    ax = axes[0, 0]
    for label, module in models.items():
        dtype = model_dtype(module)
        with torch.no_grad():
            v = module(torch.zeros(points, dtype=dtype), torch.as_tensor(xs, dtype=dtype)).numpy()
        ax.plot(xs[:, 0], v[:, 0], label=label)
    ax.set_xlabel(f"{game.state_names[0]} (others at the centre of X_GT)")
    ax.set_ylabel("V1(t=0)")
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120)
    return path


def history_figures(client, runs, out: Path, value_key=r"val.*value_mae", gamma_key=r"(^|[/._])gamma$"):
    """``training_value_mae.png`` (every run) and ``hardening.png`` (runs logging gamma, i.e. VH)."""
    paths = []
    vk, gk = re.compile(value_key), re.compile(gamma_key)
    curves, hard = [], []
    for run in runs:
        keys = list(run.data.metrics)
        vkey = next((k for k in sorted(keys) if vk.search(k) and not k.startswith("eval/")), None)
        gkey = next((k for k in sorted(keys) if gk.search(k)), None)
        ident = RunIdentity.from_tags(run.data.tags)
        method = ident.method_label if ident else None
        types = ",".join(ident.types or ()) if ident else ""
        name = f"{method or '?'} {types} {run.info.run_name or run.info.run_id[:8]}"
        if vkey:
            curves.append((name, client.get_metric_history(run.info.run_id, vkey)))
        if gkey and method == "VH":
            hist = client.get_metric_history(run.info.run_id, gkey)
            if len({m.value for m in hist}) > 1:
                hard.append((name, hist, curves[-1][1] if vkey else []))
    if curves:
        fig, axes = _figure(1, width=5.5, height=3.5)
        ax = axes[0, 0]
        for name, hist in curves:
            ax.plot([m.step for m in hist], [m.value for m in hist], label=name)
        ax.set_yscale("log")
        ax.set_xlabel("step")
        ax.set_ylabel("validation value MAE")
        ax.legend(fontsize=7)
        paths.append(out / "training_value_mae.png")
        fig.savefig(paths[-1], dpi=120)
    if hard:
        fig, axes = _figure(2, width=4.5, height=3.3)
        for name, gamma, val in hard:
            axes[0, 0].plot([m.step for m in gamma], [m.value for m in gamma], label=name)
            if val:
                axes[0, 1].plot([m.step for m in val], [m.value for m in val], label=name)
        axes[0, 0].set_xlabel("step")
        axes[0, 0].set_ylabel("penalty shape gamma")
        axes[0, 1].set_xlabel("step")
        axes[0, 1].set_ylabel("validation value MAE")
        axes[0, 1].set_yscale("log")
        axes[0, 0].legend(fontsize=7)
        paths.append(out / "hardening.png")
        fig.savefig(paths[-1], dpi=120)
    return paths
