"""The paper's tables and figures from MLflow runs.

Inputs are the runs that ``nashlab evaluate`` logged to (metrics ``eval/<label>/<name>``, artifacts
``evaluation/<label>/rollout.npz``) and the training runs' own identity (game, types, method, activation,
boundary norm, seed: its ``nashlab.*`` tags, :meth:`configs.identity.RunIdentity.from_tags`). One
:class:`Record` is one run evaluated on one test set (``label`` = the test set's domain, ``gt`` or ``xp``).

Tables (each written as ``tableN.md``, ``tableN.tex`` and ``tableN.csv``; the CSV holds the numbers,
the Markdown/LaTeX the formatted cells):

* **Table I** (Case 1, activation tanh): per test domain, player types and method: value MAE, median
  absolute value error, control MAE ``±`` its variance (the paper's "±"), avoidable collisions in percent of
  all starts with the Wilson 95% interval, the same with the continuous-time check, seeds and runs.
  ``(a,na)`` pools ``(a,na)`` and ``(na,a)`` as the paper does (errors averaged, collision counts summed).
  Several runs (seeds) of one cell: errors are averaged (``±`` their standard deviation across runs in the
  CSV), collision counts pooled. A boundary norm other than the main results' L1 is named in the method
  label, e.g. ``HL (L2)``.
* **Table II** (Case 1 ``(a,a)``, ``X_GT``): avoidable collisions per method and activation (runs with
  boundary norm L1 or unrecorded; where a method has only runs of another norm, those, with the norm named
  in the cell) and, for HL with tanh, per boundary norm present (``-`` for the other methods).
* **Table III** (incomplete information): collisions per true types and common prior, for every method with
  value models of all four type pairs (:func:`evaluation.belief.table3`); empathetic columns as in the paper,
  non-empathetic ones marked ``(NE)``.
* **Table IV** (Case 2, ``X_GT``): collisions per method (avoidable = all, the test set is collision-free).

Figures (PNG): ``trajectories_<types>_<label>.png`` (Figures 3-4: ``(d1, d2)`` projections coloured by
player 1's actual value, ground truth first, trajectories whose ground truth collides removed, the
type-a box solid grey, non-aggressive players' boxes hollow (magenta player 1, blue player 2), the start
domain dashed red, red dots at starts with avoidable collisions); ``distance_<label>.png`` (Figure 6:
centre distance over time with the threshold ``eta`` dashed red); ``value_curves_<game>_<types>.png``
(each method's ``V_1(0, x)`` along the first state component, the others at the centre of ``X_GT``);
``training_value_mae.png`` and ``hardening.png`` (validation value error over steps for every run, and
for value-hardening runs the penalty shape ``gamma`` with the validation error over steps).
"""

from __future__ import annotations

import logging
import math
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from configs.identity import RunIdentity
from evaluation.metrics import Rate, count_key
from evaluation.models import download_value_model, parse_types

log = logging.getLogger(__name__)

METHOD_ORDER = ("SL", "SSL", "HL", "VH")  # Tables I and II
PAPER_ORDER = ("HL", "SL", "SSL", "VH")  # Tables III and IV
METHOD_NAMES = {"SL": "Supervised", "SSL": "Self-supervised", "HL": "Hybrid", "VH": "Value hardening"}
TYPE_ORDER = ("a,a", "a,na", "na,na")
ACTIVATION_ORDER = ("tanh", "relu", "sin", "gelu")
_EVAL_KEY = re.compile(r"^eval/([^/]+)/(.+)$")


# --------------------------------------------------------------------------- records
@dataclass
class Record:
    """One run evaluated on one test set."""

    run_id: str
    label: str
    game: str | None
    types: tuple[str, ...] | None
    method: str | None
    activation: str | None
    boundary_norm: str | None
    seed: str | None
    metrics: dict = field(default_factory=dict)
    run_name: str | None = None

    @property
    def types_key(self) -> str:
        return ",".join(self.types) if self.types else "-"

    def rate(self, name: str) -> Rate | None:
        count, n = self.metrics.get(count_key(name)), self.metrics.get("n_starts")
        if count is None or n is None:
            return None
        return Rate.from_counts(int(round(count)), int(round(n)))


def _activation(value) -> str | None:
    if value is None:
        return None
    v = str(value).lower()
    return "sin" if v in ("sine", "sin", "siren") else v


def records_from_runs(runs) -> list[Record]:
    """Records of MLflow ``Run`` objects (only runs with ``eval/...`` metrics contribute)."""
    out = []
    for run in runs:
        by_label: dict[str, dict] = {}
        for key, value in run.data.metrics.items():
            m = _EVAL_KEY.match(key)
            if m:
                by_label.setdefault(m.group(1), {})[m.group(2)] = value
        if not by_label:
            continue
        tags = run.data.tags
        ident = RunIdentity.from_tags(tags)  # None: a run nashlab did not train; the test set names game, types
        game = ident.game if ident else tags.get("eval/game")
        types = ident.types if ident else (parse_types(tags["eval/types"]) if tags.get("eval/types") else None)
        for label, metrics in sorted(by_label.items()):
            out.append(Record(run_id=run.info.run_id, label=label, game=game, types=types,
                              method=ident.method_label if ident else None,
                              activation=_activation(ident.activation) if ident else None,
                              boundary_norm=ident.boundary_norm.upper() if ident and ident.boundary_norm else None,
                              seed=str(ident.seed) if ident else None, metrics=metrics, run_name=run.info.run_name))
    return out


def search_all_runs(client, experiment_names=None) -> list:
    """Every run of the named experiments (all experiments when ``None``)."""
    if experiment_names:
        exps = []
        for name in experiment_names:
            exp = client.get_experiment_by_name(name)
            if exp is None:
                raise ValueError(f"experiment: no MLflow experiment named {name!r}")
            exps.append(exp)
    else:
        exps = client.search_experiments()
    runs, token = [], None
    ids = [e.experiment_id for e in exps]
    if not ids:
        return runs
    while True:
        page = client.search_runs(ids, max_results=1000, page_token=token)
        runs.extend(page)
        token = page.token
        if not token:
            return runs


# --------------------------------------------------------------------------- formatting
def _num(v, digits: int = 2) -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def _pct(rate: Rate | None) -> str:
    return "n/a" if rate is None or not rate.n else rate.percent()


def _pool(rates) -> Rate | None:
    rates = [r for r in rates if r is not None]
    if not rates:
        return None
    return Rate.from_counts(sum(r.count for r in rates), sum(r.n for r in rates))


def _mean(values) -> float | None:
    values = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return float(np.mean(values)) if values else None


def _sd(values) -> float | None:
    values = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return float(np.std(values, ddof=1)) if len(values) > 1 else None


def _method_key(method) -> tuple:
    base = (method or "").split(" ")[0]
    return (METHOD_ORDER.index(base) if base in METHOD_ORDER else len(METHOD_ORDER), method or "")


def _md(text) -> str:
    return str(text).replace("|", "\\|")


def to_markdown(df: pd.DataFrame) -> str:
    cols = [_md(c) for c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    lines += ["| " + " | ".join(_md(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines) + "\n"


_TEX_HEADERS = {"|V - V̂|": r"$|V - \hat V|$", "median |V - V̂|": r"median $|V - \hat V|$",
                "|u - û| ± variance": r"$|u - \hat u| \pm$ variance", "X_GT": r"$\mathcal{X}_{GT}$",
                "X_XP": r"$\mathcal{X}_{XP}$"}


def _tex_escape(text) -> str:
    text = str(text)
    if text in _TEX_HEADERS:
        return _TEX_HEADERS[text]
    for a, b in (("\\", r"\textbackslash{}"), ("%", r"\%"), ("_", r"\_"), ("&", r"\&"), ("#", r"\#"),
                 ("±", r"$\pm$"), ("|", r"$|$")):
        text = text.replace(a, b)
    return text


def to_latex(df: pd.DataFrame, caption: str, label: str) -> str:
    """A booktabs table like the paper's (repeated leading cells left blank)."""
    cols = list(df.columns)
    lines = [r"\begin{table}[!ht]", r"\centering", rf"\caption{{{_tex_escape(caption)}}}", rf"\label{{{label}}}",
             r"\begin{tabular}{" + "l" * len(cols) + "}", r"\toprule",
             " & ".join(_tex_escape(c) for c in cols) + r" \\ \midrule"]
    previous = [None] * len(cols)
    for row in df.itertuples(index=False):
        cells = []
        for k, value in enumerate(row):
            lead = k < 2 and all(previous[j] == row[j] for j in range(k + 1))
            cells.append("" if lead else _tex_escape(value))
        lines.append(" & ".join(cells) + r" \\")
        previous = list(row)
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    return "\n".join(lines) + "\n"


@dataclass
class Table:
    name: str
    caption: str
    display: pd.DataFrame
    numbers: pd.DataFrame

    def write(self, out: Path) -> list[Path]:
        paths = [out / f"{self.name}.md", out / f"{self.name}.tex", out / f"{self.name}.csv"]
        paths[0].write_text(f"**{self.caption}**\n\n" + to_markdown(self.display))
        paths[1].write_text(to_latex(self.display, self.caption, f"table:{self.name}"))
        self.numbers.to_csv(paths[2], index=False)
        return paths


# --------------------------------------------------------------------------- tables
def _types_group(types_key: str) -> str:
    return "a,na" if types_key in ("a,na", "na,a") else types_key


def _pretty(method_label: str) -> str:
    """``"HL (L2)"`` -> ``"Hybrid (L2)"``."""
    base, _, rest = method_label.partition(" ")
    return " ".join(p for p in (METHOD_NAMES.get(base, base), rest) if p)


def _method_label(r: Record) -> str:
    label = r.method or "?"
    if r.boundary_norm and r.boundary_norm != "L1":
        label += f" ({r.boundary_norm})"
    return label


def _cell_numbers(group: list[Record]) -> dict:
    get = lambda k: [r.metrics.get(k) for r in group]  # noqa: E731
    avoid = _pool(r.rate("avoidable_collision") for r in group)
    avoid_c = _pool(r.rate("avoidable_collision_continuous") for r in group)
    coll = _pool(r.rate("collision") for r in group)
    seeds = sorted({r.seed for r in group if r.seed is not None}, key=str)
    return {
        "value_mae": _mean(get("value_mae")), "value_mae_sd": _sd(get("value_mae")),
        "value_median_ae": _mean(get("value_median_ae")),
        "control_mae": _mean(get("control_mae")),
        "control_abs_error_variance": _mean(get("control_abs_error_variance")),
        "avoidable": avoid, "avoidable_continuous": avoid_c, "collision": coll,
        "seeds": ",".join(seeds) if seeds else "n/a", "runs": len(group),
    }


def _rate_columns(prefix: str, rate: Rate | None) -> dict:
    if rate is None:
        return {f"{prefix}_count": None, f"{prefix}_n": None, f"{prefix}_rate": None, f"{prefix}_lo": None,
                f"{prefix}_hi": None}
    return {f"{prefix}_count": rate.count, f"{prefix}_n": rate.n, f"{prefix}_rate": rate.rate,
            f"{prefix}_lo": rate.lo, f"{prefix}_hi": rate.hi}


def table1(records: list[Record]) -> Table | None:
    rows = [r for r in records if r.game == "intersection" and r.activation in (None, "tanh")
            and "avoidable_collisions" in r.metrics]  # test sets with ground truth only
    if not rows:
        return None
    groups: dict[tuple, list[Record]] = {}
    for r in rows:
        groups.setdefault((r.label, _types_group(r.types_key), _method_label(r)), []).append(r)
    label_order = lambda lab: ({"gt": 0, "xp": 1}.get(lab, 2), lab)  # noqa: E731
    type_order = lambda t: (TYPE_ORDER.index(t) if t in TYPE_ORDER else 9, t)  # noqa: E731
    keys = sorted(groups, key=lambda k: (label_order(k[0]), type_order(k[1]), _method_key(k[2])))
    display, numbers = [], []
    for label, types, method in keys:
        c = _cell_numbers(groups[(label, types, method)])
        domain = {"gt": "X_GT", "xp": "X_XP"}.get(label, label)
        control = "n/a" if c["control_mae"] is None else \
            f"{_num(c['control_mae'])} ± {_num(c['control_abs_error_variance'])}"
        display.append({"Test domain": domain, "Player types": f"({types})", "Method": method,
                        "|V - V̂|": _num(c["value_mae"]), "median |V - V̂|": _num(c["value_median_ae"], 3),
                        "|u - û| ± variance": control, "Col.% (avoidable) [95% CI]": _pct(c["avoidable"]),
                        "Col.% continuous [95% CI]": _pct(c["avoidable_continuous"]),
                        "seeds": c["seeds"], "runs": c["runs"]})
        numbers.append({"domain": label, "types": types, "method": method,
                        **{k: c[k] for k in ("value_mae", "value_mae_sd", "value_median_ae", "control_mae",
                                             "control_abs_error_variance")},
                        **_rate_columns("avoidable", c["avoidable"]),
                        **_rate_columns("avoidable_continuous", c["avoidable_continuous"]),
                        **_rate_columns("collision", c["collision"]), "seeds": c["seeds"], "runs": c["runs"]})
    return Table("table1", "Generalization and safety performance on complete-information games (Case 1)",
                 pd.DataFrame(display), pd.DataFrame(numbers))


def table2(records: list[Record]) -> Table | None:
    rows = [r for r in records if r.game == "intersection" and r.label == "gt" and r.types_key == "a,a"
            and "avoidable_collisions" in r.metrics]
    if not rows:
        return None
    methods = sorted({r.method or "?" for r in rows}, key=_method_key)
    acts = sorted({r.activation or "tanh" for r in rows},
                  key=lambda a: (ACTIVATION_ORDER.index(a) if a in ACTIVATION_ORDER else 9, a))
    norms = sorted({r.boundary_norm for r in rows
                    if r.method == "HL" and (r.activation or "tanh") == "tanh" and r.boundary_norm})
    display, numbers = [], []
    for method in methods:
        mine = [r for r in rows if (r.method or "?") == method]
        d, nrow = {"Method": METHOD_NAMES.get(method, method)}, {"method": method}
        for act in acts:
            cell = [r for r in mine if (r.activation or "tanh") == act]
            l1 = [r for r in cell if r.boundary_norm in (None, "L1")]
            cell = l1 or cell  # the paper's activation columns use L1; say so when only another norm exists
            rate = _pool(r.rate("avoidable_collision") for r in cell)
            other = sorted({r.boundary_norm for r in cell if r.boundary_norm not in (None, "L1")})
            d[f"Activation {act}"] = _pct(rate) + (f" ({', '.join(other)})" if other and rate else "")
            nrow.update(_rate_columns(f"activation_{act}", rate))
        for norm in norms:
            if method != "HL":
                d[f"Boundary norm {norm}"] = "-"
                nrow.update(_rate_columns(f"norm_{norm}", None))
                continue
            cell = [r for r in mine if (r.activation or "tanh") == "tanh" and r.boundary_norm == norm]
            rate = _pool(r.rate("avoidable_collision") for r in cell)
            d[f"Boundary norm {norm}"] = _pct(rate)
            nrow.update(_rate_columns(f"norm_{norm}", rate))
        display.append(d)
        numbers.append(nrow)
    return Table("table2", "Safety performance (avoidable Col.%) with different activation functions (L1) and "
                 "boundary norms (tanh); Case 1 (a,a), X_GT", pd.DataFrame(display), pd.DataFrame(numbers))


def table3_from_long(long: pd.DataFrame) -> Table | None:
    """Table III from :func:`evaluation.belief.table3` output."""
    if long is None or long.empty:
        return None
    methods = list(dict.fromkeys(long["method"]))  # as given (the paper: Hybrid, Supervised)
    display = []
    for (types, p), group in long.groupby(["true_types", "p"], sort=False):
        d = {"True types": f"({types})", "Initial common belief (p1, p2)": f"({p:g}, {p:g})"}
        for decision in ("empathetic", "non_empathetic"):
            for method in methods:
                cell = group[(group["method"] == method) & (group["decision"] == decision)]
                if cell.empty:
                    continue
                rate = Rate.from_counts(int(cell["collisions"].iloc[0]), int(cell["n"].iloc[0]))
                name = METHOD_NAMES.get(method, method) + (" (NE)" if decision == "non_empathetic" else "")
                d[name] = _pct(rate)
        display.append(d)
    numbers = long.copy()
    return Table("table3", "Safety performance (Col.%) in uncontrolled intersections with incomplete information",
                 pd.DataFrame(display), numbers)


def table4(records: list[Record]) -> Table | None:
    rows = [r for r in records if r.game == "narrow_road" and r.activation in (None, "tanh")]
    if not rows:
        return None
    labels = sorted({r.label for r in rows}, key=lambda lab: (lab != "gt", lab))
    methods = sorted({_method_label(r) for r in rows},
                     key=lambda m: (PAPER_ORDER.index(m) if m in PAPER_ORDER else len(PAPER_ORDER), m))
    display, numbers = [], []
    for label in labels:
        d = {"": f"Col.% ({ {'gt': 'X_GT'}.get(label, label) })"}
        for method in methods:
            cell = [r for r in rows if r.label == label and _method_label(r) == method]
            rate = _pool((r.rate("avoidable_collision") or r.rate("collision")) for r in cell)
            d[method] = _pct(rate) if cell else "n/a"
            numbers.append({"domain": label, "method": method, **_rate_columns("collision", rate),
                            "seeds": ",".join(sorted({r.seed for r in cell if r.seed is not None})) or "n/a",
                            "runs": len(cell)})
        display.append(d)
    return Table("table4", "Safety performance (Col.%) on the narrow road (Case 2), tanh",
                 pd.DataFrame(display), pd.DataFrame(numbers))


# --------------------------------------------------------------------------- figures
def _figure(ncols: int, nrows: int = 1, width: float = 3.2, height: float = 3.0):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width * ncols, height * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


def _draw_boxes(ax, game) -> None:
    from matplotlib.patches import Rectangle

    from games.intersection import THETA

    lo, hi = game.window(1.0)
    ax.add_patch(Rectangle((lo, lo), hi - lo, hi - lo, color="0.6", alpha=0.8, zorder=1))
    t1, t2 = (THETA[t] for t in game.types)
    if t1 != 1.0:
        l1, h1 = game.window(t1)
        ax.add_patch(Rectangle((l1, lo), h1 - l1, hi - lo, fill=False, edgecolor="magenta", lw=1.2, zorder=3))
    if t2 != 1.0:
        l2, h2 = game.window(t2)
        ax.add_patch(Rectangle((lo, l2), hi - lo, h2 - l2, fill=False, edgecolor="blue", lw=1.2, zorder=3))


def trajectory_panels(game, panels: list[tuple[str, dict]], path: Path, domain=None) -> Path:
    """Figures 3-4: ``panels`` = ``[(title, arrays)]`` with ``x[N, T, n]``, ``value[N, T, 2]`` and optionally
    ``avoidable[N]`` and ``gt_collided[N]`` (trajectories whose ground truth collides are left out)."""
    from matplotlib.collections import LineCollection
    from matplotlib.colors import Normalize
    from matplotlib.patches import Rectangle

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
            ax.add_patch(Rectangle((domain.lower[0], domain.lower[2]), domain.upper[0] - domain.lower[0],
                                   domain.upper[2] - domain.lower[2], fill=False, edgecolor="red", ls="--", lw=1))
        if len(x):
            seg = np.stack([x[:, :-1][..., [0, 2]], x[:, 1:][..., [0, 2]]], axis=2).reshape(-1, 2, 2)
            lc = LineCollection(seg, cmap="viridis", norm=norm, linewidths=0.6, zorder=2)
            lc.set_array(v[:, :-1].ravel())
            mappable = ax.add_collection(lc)
        avoid = np.asarray(a.get("avoidable", np.zeros(len(a["x"]))), dtype=float)[mask]
        hits = np.nan_to_num(avoid) > 0
        if hits.any():
            ax.scatter(x[hits, 0, 0], x[hits, 0, 2], s=10, c="red", zorder=4)
        ax.set_xlim(15, 105)
        ax.set_ylim(15, 105)
        ax.set_aspect("equal")
        ax.set_xlabel("d1 [m]")
        ax.set_ylabel("d2 [m]")
        ax.set_title(title, fontsize=9)
    if mappable is not None:
        fig.colorbar(mappable, ax=axes[0].tolist(), label="V1 (actual)", shrink=0.8)
    fig.savefig(path, dpi=120)
    return path


def distance_panels(game, panels: list[tuple[str, dict]], path: Path) -> Path:
    """Figure 6: centre distance over time per panel, the collision threshold dashed red."""
    fig, axes = _figure(len(panels))
    for ax, (title, a) in zip(axes[0], panels):
        t = np.asarray(a.get("t", np.arange(np.asarray(a["x"]).shape[1])))
        dist = np.asarray(game.distance(np.asarray(a["x"], dtype=float)))
        ax.plot(t, dist.T, lw=0.5, alpha=0.4, color="tab:blue")
        ax.axhline(game.eta, color="red", ls="--", lw=1)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("distance [m]")
        ax.set_title(title, fontsize=9)
    fig.savefig(path, dpi=120)
    return path


def single_model_figure(game, arrays: dict, title: str, out: Path, domain=None) -> Path | None:
    """The one-model figure ``nashlab evaluate`` writes (ground truth first when present)."""
    from games.intersection import Intersection
    from games.narrow_road import NarrowRoad

    panels = []
    if "gt_x" in arrays:
        panels.append(("ground truth", {"x": arrays["gt_x"], "value": arrays["gt_value"], "t": arrays["gt_t"],
                                        "gt_collided": arrays["gt_collided"]}))
    model = {"x": arrays["x"], "value": arrays["value"], "t": arrays["t"], "avoidable": arrays.get("avoidable")}
    if "gt_collided" in arrays:
        model["gt_collided"] = arrays["gt_collided"]
    panels.append((title, model))
    if isinstance(game, Intersection):
        return trajectory_panels(game, panels, Path(out) / "trajectories.png", domain)
    if isinstance(game, NarrowRoad):
        return distance_panels(game, panels, Path(out) / "distance.png")
    return None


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


# --------------------------------------------------------------------------- the whole report
@dataclass(frozen=True)
class ReportSettings:
    experiments: tuple[str, ...] | None = None
    #: only these run ids (of the experiments above); every one must exist
    runs: tuple[str, ...] | None = None
    belief: bool = True
    belief_methods: tuple[str, ...] | None = None  # every method with all four type pairs by default
    belief_starts: np.ndarray | None = field(default=None, compare=False)
    belief_n: int = 150
    belief_seed: int = 0
    figures: bool = True
    log_to_mlflow: bool = True
    report_experiment: str = "nashlab-reports"
    #: artifact root of a newly created report experiment (default: ``OUT/mlartifacts``); the CLI passes
    #: the work directory's
    artifact_location: str | None = None


def _pick(records: list[Record]) -> Record:
    """The representative run of a cell: tanh/unrecorded activation first, then the lowest seed."""
    return sorted(records, key=lambda r: (r.activation not in (None, "tanh"), r.boundary_norm not in (None, "L1"),
                                          str(r.seed)))[0]


def _download(client, run_id: str, path: str, target: Path) -> Path | None:
    try:
        return Path(client.download_artifacts(run_id, path, str(target)))
    except Exception as exc:  # a run without that artifact: the figure goes without it
        log.warning("run %s: cannot fetch %s (%s)", run_id, path, type(exc).__name__)
        return None


def _download_model(client, run_id: str, target: Path) -> Path | None:
    try:
        return download_value_model(client, run_id, target)
    except FileNotFoundError as exc:
        log.warning("%s; left out", exc)
        return None


def _load_module(path: Path):
    from evaluation.closed_loop import prepare_model
    from evaluation.models import load_torchscript

    return prepare_model(load_torchscript(path)[0])


def build_report(tracking_uri: str, out, settings: ReportSettings = ReportSettings()) -> dict:
    """Write every table and figure that the runs in ``tracking_uri`` support into ``out``.

    Returns ``{"tables": {name: Table}, "files": [paths], "report_run_id": id | None}``.
    """
    from mlflow.tracking import MlflowClient

    from games.registry import make_game

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    client = MlflowClient(tracking_uri=tracking_uri)
    runs = search_all_runs(client, settings.experiments)
    runs = [r for r in runs if r.data.tags.get("nashlab.kind") != "report"]
    if settings.runs:
        wanted = set(settings.runs)
        missing = sorted(wanted - {r.info.run_id for r in runs})
        if missing:
            raise ValueError(f"run: no such training run in {tracking_uri}: {', '.join(missing)}")
        runs = [r for r in runs if r.info.run_id in wanted]
    records = records_from_runs(runs)
    if not records:
        raise ValueError(f"tracking-uri: no run in {tracking_uri} carries evaluation metrics (eval/...); "
                         "run `nashlab evaluate --model RUN_ID --test DIR` first")
    tables = {t.name: t for t in (table1(records), table2(records), None, table4(records)) if t is not None}
    files: list[Path] = []
    scratch = Path(tempfile.mkdtemp(prefix="nashlab-report-"))

    if settings.belief:
        t3 = _belief_table(client, records, settings, scratch)
        if t3 is not None:
            tables["table3"] = t3
    for name in sorted(tables):
        files += tables[name].write(out)

    if settings.figures:
        files += _figures(client, runs, records, out, scratch, make_game)
    md = ["# nashlab report", ""]
    for name in sorted(tables):
        md += [f"## {name}", "", (out / f"{name}.md").read_text(), ""]
    md += [f"![{p.stem}]({p.name})" for p in files if p.suffix == ".png"]
    (out / "report.md").write_text("\n".join(md) + "\n")
    files.append(out / "report.md")

    run_id = None
    if settings.log_to_mlflow:
        exp = client.get_experiment_by_name(settings.report_experiment)
        exp_id = exp.experiment_id if exp else client.create_experiment(
            settings.report_experiment, artifact_location=settings.artifact_location or (out.resolve() / "mlartifacts")
            .as_uri())
        run = client.create_run(exp_id, tags={"nashlab.kind": "report", "mlflow.runName": "report"})
        run_id = run.info.run_id
        for p in files:
            client.log_artifact(run_id, str(p))
        client.set_terminated(run_id)
    return {"tables": tables, "files": files, "report_run_id": run_id}


def _belief_table(client, records, settings: ReportSettings, scratch: Path) -> Table | None:
    from evaluation.belief import BeliefSettings, table3
    from evaluation.closed_loop import autograd_costates
    from games.registry import make_game

    pairs = [("a", "a"), ("a", "na"), ("na", "a"), ("na", "na")]
    case1 = [r for r in records if r.game == "intersection" and r.types and r.activation in (None, "tanh")]
    present = {r.method for r in case1 if r.method}
    methods = [m for m in (settings.belief_methods or PAPER_ORDER) if m in present]
    oracles_by_method = {}
    for method in methods:
        oracles = {}
        for pair in pairs:
            cell = [r for r in case1 if r.method == method and tuple(r.types) == pair]
            if not cell:
                break
            rec = _pick(cell)
            path = _download_model(client, rec.run_id, scratch / rec.run_id)
            if path is None:
                break
            oracles[pair] = autograd_costates(_load_module(path))
        if len(oracles) == len(pairs):
            oracles_by_method[method] = oracles
        else:
            log.info("table3: %s lacks a value model for some type pair; left out", method)
    if not oracles_by_method:
        log.info("table3: no method has value models for all four type pairs; Table III skipped")
        return None
    game = make_game("intersection")
    starts = settings.belief_starts
    if starts is None:
        starts = game.sample("gt", settings.belief_n, np.random.default_rng(settings.belief_seed))
    return table3_from_long(table3(game, oracles_by_method, starts, BeliefSettings()))


def _figures(client, runs, records, out: Path, scratch: Path, make_game) -> list[Path]:
    files: list[Path] = []
    cells: dict[tuple, dict[str, list[Record]]] = {}
    for r in records:
        if r.game in ("intersection", "narrow_road"):
            cells.setdefault((r.game, r.types_key, r.label), {}).setdefault(_method_label(r), []).append(r)
    for (game_name, types, label), by_method in sorted(cells.items()):
        params = {"types": tuple(types.split(","))} if game_name == "intersection" and types != "-" else {}
        game = make_game(game_name, **params)
        panels, gt_panel = [], None
        for method in sorted(by_method, key=_method_key):
            rec = _pick(by_method[method])
            path = _download(client, rec.run_id, f"evaluation/{label}/rollout.npz", scratch / rec.run_id / label)
            if path is None:
                continue
            a = dict(np.load(path))
            if gt_panel is None and "gt_x" in a:
                gt_panel = ("ground truth", {"x": a["gt_x"], "value": a["gt_value"], "t": a["gt_t"],
                                             "gt_collided": a["gt_collided"]})
            panels.append((_pretty(method), a))
        if not panels:
            continue
        panels = ([gt_panel] if gt_panel else []) + panels
        if game_name == "intersection":
            domain = game.domains.get(label)
            files.append(trajectory_panels(game, panels, out / f"trajectories_{types.replace(',', '_')}_{label}.png",
                                           domain))
        else:
            files.append(distance_panels(game, panels, out / f"distance_{label}.png"))
    # value curves: one figure per (game, types) over the representative model of each method
    by_gt: dict[tuple, dict[str, list[Record]]] = {}
    for r in records:
        if r.game in ("intersection", "narrow_road"):
            by_gt.setdefault((r.game, r.types_key), {}).setdefault(_method_label(r), []).append(r)
    for (game_name, types), by_method in sorted(by_gt.items()):
        params = {"types": tuple(types.split(","))} if game_name == "intersection" and types != "-" else {}
        game = make_game(game_name, **params)
        models = {}
        for method in sorted(by_method, key=_method_key):
            rec = _pick(by_method[method])
            path = _download_model(client, rec.run_id, scratch / rec.run_id / "model")
            if path is not None:
                models[_pretty(method)] = _load_module(path)
        if models:
            name = f"value_curves_{game_name}_{types.replace(',', '_')}.png"
            files.append(value_curve_figure(game, models, out / name))
    files += history_figures(client, runs, out)
    return files
