"""The paper's tables from run records (:mod:`evaluation.records`).

Tables (each written as ``tableN.md``, ``tableN.tex`` and ``tableN.csv``; the CSV holds the numbers,
the Markdown/LaTeX the formatted cells):

* **Table I** (Case 1, activation tanh): per test domain, player types and method: value MAE, median
  absolute value error, control MAE ``±`` its variance (the paper's "±"), avoidable collisions in percent of
  all starts with the Wilson 95% interval, the same with the continuous-time check, seeds and runs.
  ``(a,na)`` pools ``(a,na)`` and ``(na,a)`` as the paper does (errors averaged, collision counts summed).
  Several runs (seeds) of one cell: errors are averaged (``±`` their standard deviation across runs in the
  CSV), collision counts pooled. A boundary norm other than the main results' L1 is named in the method
  label, e.g. ``HL (L2)``. Where a cell's evaluations measured the Nash gap (``nashlab evaluate --nash-gap``), two
  more columns: the mean gap per player in value units and in percent of ``|V|`` (``P1 / P2``; averaged over the
  runs that measured it, ``n/a`` for cells none of which did; in ``(a,na)`` cells player 1 is the aggressive
  one, so an ``(na,a)`` run's players are swapped); the CSV adds the mean, median and maximum of both. Reports
  whose evaluations have no Nash gap have neither column.
* **Table II** (Case 1 ``(a,a)``, ``X_GT``): avoidable collisions per method and activation (runs with
  boundary norm L1 or unrecorded; where a method has only runs of another norm, those, with the norm named
  in the cell) and, for HL with tanh, per boundary norm present (``-`` for the other methods).
* **Table III** (incomplete information): collisions per true types and common prior, for every method with
  value models of all four type pairs (:func:`evaluation.belief.table3`); empathetic columns as in the paper,
  non-empathetic ones marked ``(NE)``.
* **Table IV** (Case 2, ``X_GT``): collisions per method (avoidable = all, the test set is collision-free).
* **table_<game>**: a game that fills none of the paper's tables (its ``paper_tables`` is empty) gets its own,
  in Table I's layout where its test sets have ground truth, else in Table IV's (:func:`game_tables`).

A pooled rate never stands alone: where a cell pools several runs (seeds; in Table I's ``(a,na)`` also the two
type orders), the lowest and highest of those runs' own rates stand beside it, so a table does not hang on one
seed: Table I's ``per-run Col.% (min-max)`` column (``-`` for a one-run cell), a ``(per-run min-max)`` row under
each measured row of Tables II and IV (and a game's own table in Table IV's layout) where any of its cells pools
several runs; the CSVs hold them as ``*_min`` and ``*_max`` beside each ``*_rate``.

The paper's own tables carry its published numbers beside the measured ones (:mod:`evaluation.published`):
Table I three ``paper`` columns, Table II a ``(paper)`` row under each method, Table III a ``(paper)`` column per
method (its decisions are the empathetic ones), Table IV a ``(paper)`` row; the CSVs the same numbers in
``paper_*`` columns; ``-`` where the paper has no such cell (a method or norm it did not run, a game's own table).

Which records a paper table reads is the games' business (``DifferentialGame.paper_tables``), never a name here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from evaluation import published
from evaluation.metrics import Rate
from evaluation.records import Record

METHOD_ORDER = ("SL", "SSL", "HL", "VH")  # Tables I and II
PAPER_ORDER = ("HL", "SL", "SSL", "VH")  # Tables III and IV
METHOD_NAMES = {"SL": "Supervised", "SSL": "Self-supervised", "HL": "Hybrid", "VH": "Value hardening"}
TYPE_ORDER = ("a,a", "a,na", "na,na")
ACTIVATION_ORDER = ("tanh", "relu", "sine", "gelu")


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


def base_method(label) -> str:
    """``"HL (L2)"`` -> ``"HL"``: the method without the qualifiers a label adds."""
    return (label or "").split(" ")[0]


def method_key(method) -> tuple:
    base = base_method(method)
    return (METHOD_ORDER.index(base) if base in METHOD_ORDER else len(METHOD_ORDER), method or "")


def _md(text) -> str:
    return str(text).replace("|", "\\|")


def to_markdown(df: pd.DataFrame) -> str:
    """A pipe table (pandas' ``to_markdown``, through tabulate): every cell as formatted here, unpadded and not
    re-parsed as a number (``"1.10"`` stays ``"1.10"``), a cell's own ``|`` escaped (tabulate leaves it)."""
    shown = df.map(_md)
    shown.columns = [_md(c) for c in df.columns]
    return shown.to_markdown(index=False, tablefmt="pipe", stralign=None, numalign=None, disable_numparse=True) + "\n"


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
def _of(r: Record, table: str, game: str | None = None) -> bool:
    """``r`` belongs in ``table``: its game fills that paper table, or (``game`` given) it is ``game``'s."""
    return r.game == game if game else table in r.paper_tables


def _named(game: str | None, table: str, caption: str, generic: str) -> tuple[str, str]:
    return (table, caption) if game is None else (f"table_{game}", f"{generic} on the {game} game, tanh")


def _types_group(types_key: str) -> str:
    return "a,na" if types_key in ("a,na", "na,a") else types_key


def pretty_method(method_label: str) -> str:
    """``"HL (L2)"`` -> ``"Hybrid (L2)"``."""
    base, _, rest = method_label.partition(" ")
    return " ".join(p for p in (METHOD_NAMES.get(base, base), rest) if p)


def method_label(r: Record) -> str:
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
    per_run = _per_run(r.rate("avoidable_collision") for r in group)
    return {
        "avoidable_per_run": per_run,
        "value_mae": _mean(get("value_mae")), "value_mae_sd": _sd(get("value_mae")),
        "value_median_ae": _mean(get("value_median_ae")),
        "control_mae": _mean(get("control_mae")),
        "control_abs_error_variance": _mean(get("control_abs_error_variance")),
        "avoidable": avoid, "avoidable_continuous": avoid_c, "collision": coll,
        "seeds": ",".join(seeds) if seeds else "n/a", "runs": len(group),
    }


NASH_GAP_STATS = ("mean", "median", "max", "rel_mean", "rel_median", "rel_max")


def _nash_gap_numbers(group: list[Record]) -> dict:
    """The Nash gap of a cell, per player: each statistic averaged over the runs that measured it (the maxima:
    their maximum), ``None`` where none did; an ``(na,a)`` run's players swapped (player 1 = the aggressive one)."""
    out = {}
    for p in (1, 2):
        for stat in NASH_GAP_STATS:
            values = [r.metrics.get(f"nash_gap_{3 - p if r.types_key == 'na,a' else p}_{stat}") for r in group]
            values = [v for v in values if v is not None and not math.isnan(v)]
            out[f"nash_gap_{p}_{stat}"] = (max(values) if stat.endswith("max") else float(np.mean(values))) \
                if values else None
    measured = [r.metrics["nash_gap_n_starts"] for r in group if r.metrics.get("nash_gap_n_starts") is not None]
    out["nash_gap_n_starts"] = int(sum(measured)) if measured else None
    return out


def _pair(a, b, fmt) -> str:
    return "n/a" if a is None or b is None else f"{fmt(a)} / {fmt(b)}"


def _per_run(rates) -> list[float]:
    """The rates of the runs (seeds) pooled into one cell, ascending; runs without that rate left out."""
    return sorted(r.rate for r in rates if r is not None and r.n)


def _ends(per_run: list[float]) -> tuple[float | None, float | None]:
    return (per_run[0], per_run[-1]) if per_run else (None, None)


def _spread(per_run: list[float]) -> str:
    """The per-run (per-seed) spread of a pooled collision rate, ``"0.17-0.83%"`` (:func:`_per_run`); ``-``
    for a cell of fewer than two runs. Every table shows it beside its pooled rates."""
    if len(per_run) < 2:
        return "-"
    return f"{100 * per_run[0]:.2f}-{100 * per_run[-1]:.2f}%"


def _with_spreads(rows: list[tuple[dict, dict, dict]]) -> list[dict]:
    """``(measured, per-run spread, paper)`` rows of a table, flattened; the spread rows only where some cell
    pools several runs (a table of one run a cell has nothing to show in them)."""
    several = any(v != "-" for _, spread, _ in rows for v in list(spread.values())[1:])
    return [row for measured, spread, paper in rows for row in (measured, *([spread] if several else []), paper)
            if row is not None]


def _spread_columns(prefix: str, per_run: list[float]) -> dict:
    """The CSV's per-run range of a pooled rate (:func:`_per_run`): ``PREFIX_min``, ``PREFIX_max``."""
    low, high = _ends(per_run)
    return {f"{prefix}_min": low, f"{prefix}_max": high}


def _rate_columns(prefix: str, rate: Rate | None) -> dict:
    if rate is None:
        return {f"{prefix}_count": None, f"{prefix}_n": None, f"{prefix}_rate": None, f"{prefix}_lo": None,
                f"{prefix}_hi": None}
    return {f"{prefix}_count": rate.count, f"{prefix}_n": rate.n, f"{prefix}_rate": rate.rate,
            f"{prefix}_lo": rate.lo, f"{prefix}_hi": rate.hi}


def _split_by_cell(groups: dict[tuple, list[Record]]) -> dict[tuple, list[Record]]:
    """Groups whose runs are cells of more than one comparison method (an ablation's variants of one method, which
    the run identity cannot tell apart) split into one group per method, named by the comparison's label."""
    out: dict[tuple, list[Record]] = {}
    for key, group in groups.items():
        cells = {r.cell for r in group}
        if len(cells) < 2 or None in cells:
            out[key] = group
            continue
        for r in group:
            out.setdefault((*key[:-1], r.cell), []).append(r)
    return out


def table1(records: list[Record], game: str | None = None, every_activation: bool = False) -> Table | None:
    """Table I of the games that fill it; with ``game``, that game's own table ``table_<game>``, same layout. A row
    is a method as the runs' identity names it (``HL (L2)``, ``SSL-adaptive``), or, where that one name holds the
    cells of several methods of a comparison, each of them under the comparison's label. The paper's Table I is
    tanh's (the other activations are Table II's); ``every_activation`` (a comparison's own report) keeps every
    run, so that a comparison method with another activation has its row beside the others."""
    rows = [r for r in records if _of(r, "table1", game) and (every_activation or r.activation in (None, "tanh"))
            and "avoidable_collisions" in r.metrics]  # test sets with ground truth only
    if not rows:
        return None
    groups: dict[tuple, list[Record]] = {}
    for r in rows:
        groups.setdefault((r.label, _types_group(r.types_key), method_label(r)), []).append(r)
    groups = _split_by_cell(groups)
    label_order = lambda lab: ({"gt": 0, "xp": 1}.get(lab, 2), lab)  # noqa: E731
    type_order = lambda t: (TYPE_ORDER.index(t) if t in TYPE_ORDER else 9, t)  # noqa: E731
    keys = sorted(groups, key=lambda k: (label_order(k[0]), type_order(k[1]), method_key(k[2])))
    with_gap = any("nash_gap_n_starts" in r.metrics for r in rows)  # else Table I has no Nash gap columns
    display, numbers = [], []
    for label, types, method in keys:
        c = _cell_numbers(groups[(label, types, method)])
        domain = {"gt": "X_GT", "xp": "X_XP"}.get(label, label)
        control = "n/a" if c["control_mae"] is None else \
            f"{_num(c['control_mae'])} ± {_num(c['control_abs_error_variance'])}"
        # the paper's cell of the same method whatever its boundary norm (the reference's HL uses L2 itself)
        paper = published.TABLE1.get((label, types, base_method(method))) if game is None else None
        display.append({"Test domain": domain, "Player types": f"({types})", "Method": method,
                        "|V - V̂|": _num(c["value_mae"]), "median |V - V̂|": _num(c["value_median_ae"], 3),
                        "|u - û| ± variance": control, "Col.% (avoidable) [95% CI]": _pct(c["avoidable"]),
                        "Col.% continuous [95% CI]": _pct(c["avoidable_continuous"]),
                        "paper |V - V̂|": _num(paper.value_mae) if paper else "-",
                        "paper |u - û| ± variance": f"{paper.control_mae:.2f} ± {paper.control_var:.2f}"
                        if paper else "-", "paper Col.%": published.pct(paper.collisions_pct if paper else None),
                        "per-run Col.% (min-max)": _spread(c["avoidable_per_run"]), "seeds": c["seeds"],
                        "runs": c["runs"]})
        numbers.append({"domain": label, "types": types, "method": method,
                        **{k: c[k] for k in ("value_mae", "value_mae_sd", "value_median_ae", "control_mae",
                                             "control_abs_error_variance")},
                        **_rate_columns("avoidable", c["avoidable"]),
                        **_rate_columns("avoidable_continuous", c["avoidable_continuous"]),
                        **_rate_columns("collision", c["collision"]),
                        **_spread_columns("avoidable", c["avoidable_per_run"]), "seeds": c["seeds"], "runs": c["runs"],
                        **{f"paper_{k}": getattr(paper, k) if paper else None for k in published.Table1Cell._fields}})
        if with_gap:
            g, row = _nash_gap_numbers(groups[(label, types, method)]), display[-1]
            tail = {k: row.pop(k) for k in ("per-run Col.% (min-max)", "seeds", "runs")}  # the gap before these
            row["Nash gap P1 / P2"] = _pair(g["nash_gap_1_mean"], g["nash_gap_2_mean"], lambda v: f"{v:.3g}")
            row["Nash gap % of |V| P1 / P2"] = _pair(g["nash_gap_1_rel_mean"], g["nash_gap_2_rel_mean"],
                                                     lambda v: f"{100 * v:.2f}")
            row.update(tail)
            numbers[-1].update(g)
    return Table(*_named(game, "table1", "Generalization and safety performance on complete-information games (Case 1)",
                         "Generalization and safety performance"), pd.DataFrame(display), pd.DataFrame(numbers))


def table2(records: list[Record]) -> Table | None:
    rows = [r for r in records if _of(r, "table2") and r.label == "gt" and r.types_key == "a,a"
            and "avoidable_collisions" in r.metrics]
    if not rows:
        return None
    methods = sorted({r.method or "?" for r in rows}, key=method_key)
    acts = sorted({r.activation or "tanh" for r in rows},
                  key=lambda a: (ACTIVATION_ORDER.index(a) if a in ACTIVATION_ORDER else 9, a))
    norms = sorted({r.boundary_norm for r in rows
                    if r.method == "HL" and (r.activation or "tanh") == "tanh" and r.boundary_norm})
    shown, numbers = [], []
    for method in methods:
        mine = [r for r in rows if (r.method or "?") == method]
        name = METHOD_NAMES.get(method, method)
        d, spread, nrow = {"Method": name}, {"Method": f"{name} (per-run min-max)"}, {"method": method}
        for act in acts:
            cell = [r for r in mine if (r.activation or "tanh") == act]
            l1 = [r for r in cell if r.boundary_norm in (None, "L1")]
            cell = l1 or cell  # the paper's activation columns use L1; say so when only another norm exists
            rate = _pool(r.rate("avoidable_collision") for r in cell)
            per_run = _per_run(r.rate("avoidable_collision") for r in cell)
            other = sorted({r.boundary_norm for r in cell if r.boundary_norm not in (None, "L1")})
            d[f"Activation {act}"] = _pct(rate) + (f" ({', '.join(other)})" if other and rate else "")
            spread[f"Activation {act}"] = _spread(per_run)
            nrow.update(_rate_columns(f"activation_{act}", rate))
            nrow.update(_spread_columns(f"activation_{act}", per_run))
        for norm in norms:
            if method != "HL":
                d[f"Boundary norm {norm}"] = spread[f"Boundary norm {norm}"] = "-"
                nrow.update(_rate_columns(f"norm_{norm}", None))
                nrow.update(_spread_columns(f"norm_{norm}", []))
                continue
            cell = [r for r in mine if (r.activation or "tanh") == "tanh" and r.boundary_norm == norm]
            rate = _pool(r.rate("avoidable_collision") for r in cell)
            per_run = _per_run(r.rate("avoidable_collision") for r in cell)
            d[f"Boundary norm {norm}"] = _pct(rate)
            spread[f"Boundary norm {norm}"] = _spread(per_run)
            nrow.update(_rate_columns(f"norm_{norm}", rate))
            nrow.update(_spread_columns(f"norm_{norm}", per_run))
        paper = {f"activation_{act}": published.TABLE2_ACTIVATION.get((method, act)) for act in acts}
        paper.update({f"norm_{norm}": published.TABLE2_NORM.get(norm) if method == "HL" else None for norm in norms})
        nrow.update({f"paper_{k}_pct": v for k, v in paper.items()})
        numbers.append(nrow)
        shown.append((d, spread, {"Method": f"{name} (paper)",
                                  **{col: published.pct(paper[key]) for col, key in zip(list(d)[1:], paper)}}))
    return Table("table2", "Safety performance (avoidable Col.%) with different activation functions (L1) and "
                 "boundary norms (tanh); Case 1 (a,a), X_GT", pd.DataFrame(_with_spreads(shown)),
                 pd.DataFrame(numbers))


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
        for method in methods:  # the paper's decisions are the empathetic ones
            d[METHOD_NAMES.get(method, method) + " (paper)"] = published.pct(published.TABLE3.get((types, p, method)))
        display.append(d)
    numbers = long.copy()
    numbers["paper_pct"] = [published.TABLE3.get((t, p, m)) if d == "empathetic" else None
                            for t, p, m, d in zip(long["true_types"], long["p"], long["method"], long["decision"])]
    return Table("table3", "Safety performance (Col.%) in uncontrolled intersections with incomplete information",
                 pd.DataFrame(display), numbers)


def table4(records: list[Record], game: str | None = None) -> Table | None:
    """Table IV of the games that fill it; with ``game``, that game's own table ``table_<game>``, same layout."""
    rows = [r for r in records if _of(r, "table4", game) and r.activation in (None, "tanh")]
    if not rows:
        return None
    labels = sorted({r.label for r in rows}, key=lambda lab: (lab != "gt", lab))
    methods = sorted({method_label(r) for r in rows},  # "HL (L2)" in HL's place
                     key=lambda m: (PAPER_ORDER.index(base_method(m)) if base_method(m) in PAPER_ORDER
                                    else len(PAPER_ORDER), m))
    shown, numbers = [], []
    for label in labels:
        domain = {"gt": "X_GT"}.get(label, label)
        d, spread = {"": f"Col.% ({domain})"}, {"": f"per-run Col.% (min-max, {domain})"}
        for method in methods:
            cell = [r for r in rows if r.label == label and method_label(r) == method]
            rates = [r.rate("avoidable_collision") or r.rate("collision") for r in cell]
            rate, per_run = _pool(rates), _per_run(rates)
            d[method] = _pct(rate) if cell else "n/a"
            spread[method] = _spread(per_run)
            numbers.append({"domain": label, "method": method, **_rate_columns("collision", rate),
                            **_spread_columns("collision", per_run),
                            "seeds": ",".join(sorted({r.seed for r in cell if r.seed is not None})) or "n/a",
                            "runs": len(cell),
                            "paper_pct": published.TABLE4.get(base_method(method)) if game is None and label == "gt"
                            else None})
        shown.append((d, spread, None))
    display = _with_spreads(shown)
    if game is None and "gt" in labels:  # the paper's cell of the same method, whatever its boundary norm
        display.append({"": "Col.% (paper, X_GT)",
                        **{m: published.pct(published.TABLE4.get(base_method(m))) for m in methods}})
    return Table(*_named(game, "table4", "Safety performance (Col.%) on the narrow road (Case 2), tanh",
                         "Safety performance (Col.%)"), pd.DataFrame(display), pd.DataFrame(numbers))


def game_tables(records: list[Record]) -> list[Table]:
    """Its own table ``table_<game>`` for every registered game that fills none of the paper's tables: Table I's
    layout where its test sets have ground truth, else Table IV's."""
    names = sorted({r.game for r in records if r.game_class is not None and not r.paper_tables})
    return [t for t in ((table1(records, name) or table4(records, name)) for name in names) if t is not None]
