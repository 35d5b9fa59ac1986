"""The whole report: every table and figure the evaluated MLflow runs support, written and logged.

Runs are read as :mod:`evaluation.records`, tabulated by :mod:`evaluation.tables` and drawn by
:mod:`evaluation.figures`; :func:`build_report` writes them into one directory (``report.md`` links them
all) and logs them to a report run.
"""

from __future__ import annotations

import json
import logging
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from configs.tracking_store import RUNS_TAG, check_tracking_uri, reap_dead_runs
from evaluation.figures import distance_panels, history_figures, trajectory_panels, value_curve_figure
from evaluation.models import download_value_model
from evaluation.pipeline import check_output_dir
from evaluation.records import Record, records_from_runs, search_all_runs
from evaluation.tables import (
    PAPER_ORDER,
    Table,
    game_tables,
    method_key,
    method_label,
    pretty_method,
    table1,
    table2,
    table3_from_long,
    table4,
)

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------- the whole report
@dataclass(frozen=True)
class ReportSettings:
    experiments: tuple[str, ...] | None = None
    #: only these run ids (of the experiments above); every one must exist
    runs: tuple[str, ...] | None = None
    belief: bool = True
    belief_methods: tuple[str, ...] | None = None  # every method with all four type pairs by default
    #: Table III acts with these models (files, run ids, ``models:/`` URIs; see :func:`belief_models`) instead
    #: of the store's runs; with them the store may be missing or hold no evaluated run (Table III only)
    belief_models: tuple[str, ...] | None = None
    belief_starts: np.ndarray | None = field(default=None, compare=False)
    belief_n: int = 150
    belief_seed: int = 0
    figures: bool = True
    log_to_mlflow: bool = True
    report_experiment: str = "nashlab-reports"
    #: artifact root of a newly created report experiment (default: ``OUT/mlartifacts``); the CLI passes
    #: the work directory's
    artifact_location: str | None = None
    #: torch device of Table III's value models (its rollouts' costates); figures are drawn on the CPU
    device: str = "cpu"
    #: Table I holds every run whatever its activation (a comparison's own report: each of its methods a row),
    #: not only tanh's as the paper's
    every_activation: bool = False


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


def _load_module(path: Path, device: str = "cpu"):
    from evaluation.closed_loop import prepare_model
    from evaluation.models import load_torchscript

    return prepare_model(load_torchscript(path, device)[0])


REPORT_HEADING = "# nashlab report"


def check_report_dir(out: Path) -> None:
    """``out`` may be written: new, empty, or an earlier nashlab report (its ``report.md`` says so)."""
    def earlier(path: Path) -> bool:
        try:
            return (path / "report.md").read_text().startswith(REPORT_HEADING)
        except (OSError, UnicodeDecodeError):
            return False

    check_output_dir(out, "--out", earlier, "an earlier nashlab report")


def check_store(tracking_uri: str, field: str = "--tracking-uri") -> None:
    """An embedded (sqlite) store must exist: opening a missing one would create an empty ``mlflow.db``."""
    if tracking_uri.startswith("sqlite:///") and not Path(tracking_uri.removeprefix("sqlite:///")).is_file():
        where = Path(tracking_uri.removeprefix("sqlite:///"))
        raise FileNotFoundError(f"{field}: no MLflow store at {where} (nothing was trained or evaluated there); "
                                f"give the {'work directory' if field == '--workdir' else 'store'} of your runs")


def build_report(tracking_uri: str, out, settings: ReportSettings | None = None, *,
                 field: str = "--tracking-uri") -> dict:
    """Write every table and figure that the runs in ``tracking_uri`` support into ``out``.

    Refused before anything is created: an unreachable tracking server, a missing sqlite store, an ``out``
    that holds anything but an earlier report, no evaluated run (or a ``settings.runs`` id that does not exist
    or is not evaluated), given Table III models that do not make a table (:func:`belief_models`). With
    ``settings.belief_models`` a missing sqlite store or one without evaluated runs is accepted: the report is
    then Table III alone, not logged to MLflow when there is no store. ``field`` names the flag that chose the
    store in those messages. Returns
    ``{"tables": {name: Table}, "files": [paths], "report_run_id": id | None}``; the report run's tag
    ``nashlab.runs`` lists (JSON) the training runs it tabulates.
    RUNNING runs whose process died are marked FAILED first.
    """
    from mlflow.tracking import MlflowClient

    from games.registry import make_game

    settings = settings or ReportSettings()
    out = Path(out)
    given = bool(settings.belief and settings.belief_models)
    check_tracking_uri(tracking_uri)  # an unreachable server fails here, in seconds
    # with given Table III models a missing embedded store is no error: the report is Table III alone, and
    # nothing is created there
    use_store = not (given and tracking_uri.startswith("sqlite:///")
                     and not Path(tracking_uri.removeprefix("sqlite:///")).is_file())
    if use_store or settings.runs:
        check_store(tracking_uri, field)
    check_report_dir(out)
    client, runs, records = None, [], []
    if use_store:
        reap_dead_runs(tracking_uri)  # a killed training's run is FAILED before the runs are read
        client = MlflowClient(tracking_uri=tracking_uri)
        runs = search_all_runs(client, settings.experiments)
        runs = [r for r in runs if r.data.tags.get("nashlab.kind") != "report"]
    if settings.runs:
        wanted = set(settings.runs)
        missing = sorted(wanted - {r.info.run_id for r in runs})
        if missing:
            raise ValueError(f"--run: no run {', '.join(missing)} in {tracking_uri}; check the id and {field}")
        runs = [r for r in runs if r.info.run_id in wanted]
    records = records_from_runs(runs)
    if settings.runs:
        unevaluated = sorted(set(settings.runs) - {r.run_id for r in records})
        if unevaluated:
            first = unevaluated[0]
            raise ValueError(f"--run: run {', '.join(unevaluated)} exists but has not been evaluated; run "
                             f"`nashlab evaluate --model {first} --test DIR` first")
    if not records and not given:
        raise ValueError(f"{field}: no run in {tracking_uri} has been evaluated (no eval/... metrics); run "
                         "`nashlab evaluate --model RUN_ID --test DIR` first")
    scratch = Path(tempfile.mkdtemp(prefix="nashlab-report-"))
    belief_given = None
    if given:  # loaded (and refused) before anything is written
        belief_given = belief_models(settings.belief_models, tracking_uri if use_store else None, scratch,
                                     settings.belief_methods, device=settings.device)
    if not records:
        log.info("report: no evaluated run in %s; the report is Table III of the given models",
                 tracking_uri if use_store else "(no store)")
    out.mkdir(parents=True, exist_ok=True)
    tables = {t.name: t for t in (table1(records, every_activation=settings.every_activation), table2(records),
                                  table4(records), *game_tables(records)) if t is not None} if records else {}
    files: list[Path] = []

    if belief_given is not None:
        tables["table3"] = _table3(*belief_given, settings)
    elif settings.belief:
        t3 = _belief_table(client, records, settings, scratch)
        if t3 is not None:
            tables["table3"] = t3
    for name in sorted(tables):
        files += tables[name].write(out)

    if settings.figures and records:
        files += _figures(client, runs, records, out, scratch, make_game)
    md = [REPORT_HEADING, ""]
    for name in sorted(tables):
        md += [f"## {name}", "", (out / f"{name}.md").read_text(), ""]
    md += [f"![{p.stem}]({p.name})" for p in files if p.suffix == ".png"]
    (out / "report.md").write_text("\n".join(md) + "\n")
    files.append(out / "report.md")

    run_id = None
    if settings.log_to_mlflow and client is None:
        log.info("report: no MLflow store at %s; the report is not logged", tracking_uri)
    if settings.log_to_mlflow and client is not None:
        exp = client.get_experiment_by_name(settings.report_experiment)
        # a tracking server keeps the artifacts itself (mlflow-artifacts:), so its UI shows them
        local = tracking_uri.startswith(("sqlite:", "file:"))
        location = (settings.artifact_location or (out.resolve() / "mlartifacts").as_uri()) if local else None
        exp_id = exp.experiment_id if exp else client.create_experiment(settings.report_experiment,
                                                                        artifact_location=location)
        tabulated = json.dumps(sorted({r.run_id for r in records}))
        # a tag holds at most 8000 characters (about 230 run ids); the artifact runs.json always holds them all
        listed = tabulated if len(tabulated) <= 8000 else "too many for a tag: see the artifact runs.json"
        run = client.create_run(exp_id, tags={"nashlab.kind": "report", RUNS_TAG: listed,
                                              "mlflow.note.content": f"report of {len(records)} evaluations"})
        run_id = run.info.run_id
        client.set_tag(run_id, "mlflow.runName", f"report-{run_id[:6]}")
        client.log_text(run_id, tabulated, "runs.json")
        if belief_given is not None:
            client.log_text(run_id, json.dumps(list(settings.belief_models)), "belief_models.json")
        for p in files:
            client.log_artifact(run_id, str(p))
        client.set_terminated(run_id)
    return {"tables": tables, "files": files, "report_run_id": run_id}


PAIRS = (("a", "a"), ("a", "na"), ("na", "a"), ("na", "na"))


def _belief_table(client, records, settings: ReportSettings, scratch: Path) -> Table | None:
    """Table III acting with the value models of the store's runs: per method, the representative run of each
    of the four type pairs (a method without all four is left out, logged)."""
    from evaluation.closed_loop import autograd_costates

    names = sorted({r.game for r in records if "table3" in r.paper_tables})
    if not names:
        return None
    if len(names) > 1:
        log.warning("table3: games %s all claim Table III; it shows %s only", ", ".join(names), names[0])
    case1 = [r for r in records if r.game == names[0] and r.types and r.activation in (None, "tanh")]
    present = {r.method for r in case1 if r.method}
    methods = [m for m in (settings.belief_methods or PAPER_ORDER) if m in present]
    oracles_by_method = {}
    for method in methods:
        oracles = {}
        for pair in PAIRS:
            cell = [r for r in case1 if r.method == method and tuple(r.types) == pair]
            if not cell:
                break
            rec = _pick(cell)
            path = _download_model(client, rec.run_id, scratch / rec.run_id)
            if path is None:
                break
            oracles[pair] = autograd_costates(_load_module(path, settings.device))
        if len(oracles) == len(PAIRS):
            oracles_by_method[method] = oracles
        else:
            log.info("table3: %s lacks a value model for some type pair; left out", method)
    if not oracles_by_method:
        log.info("table3: no method has value models for all four type pairs; Table III skipped")
        return None
    return _table3(names[0], oracles_by_method, settings)


def belief_models(specs, tracking_uri: str | None, scratch: Path,
                  methods: tuple[str, ...] | None = None, device: str = "cpu") -> tuple[str, dict]:
    """The game and ``{method: {type pair: oracle}}`` of explicitly given models (``--belief-model``).

    ``specs`` are anything ``nashlab evaluate --model`` takes (exported files, run ids, ``models:/`` URIs);
    each must carry its nashlab identity (game, type pair, method). Given models are the user's choice, so
    every inconsistency is refused rather than dropped: no identity, two games, a game without Table III,
    two models of one method and type pair, a method short of a type pair, a ``methods`` name none has.
    """
    from evaluation.closed_loop import autograd_costates
    from evaluation.models import load_model
    from games.registry import make_game

    loaded: dict[str, dict[tuple[str, ...], object]] = {}
    sources: dict[tuple[str, tuple[str, ...]], str] = {}
    games: dict[str, str] = {}
    for k, spec in enumerate(specs):
        model = load_model(spec, tracking_uri, device=device, download_dir=scratch / f"belief-{k}")
        info = model.info
        if info.identity is None or not info.method or not info.types:
            raise ValueError(f"--belief-model: {spec} carries no nashlab identity (its method and type pair are "
                             "unknown); give the value_model.pt that `nashlab train` exported, or its run id")
        games.setdefault(info.game, spec)
        pair = tuple(info.types)
        if (info.method, pair) in sources:
            raise ValueError(f"--belief-model: {sources[info.method, pair]} and {spec} are both {info.method} on "
                             f"({','.join(pair)}); give one model a method and type pair")
        sources[info.method, pair] = spec
        loaded.setdefault(info.method, {})[pair] = autograd_costates(model.module)
    if len(games) > 1:
        raise ValueError(f"--belief-model: the models are of different games ({', '.join(sorted(games))}); "
                         "Table III is one game's")
    (game_name,) = games
    if "table3" not in getattr(type(make_game(game_name)), "paper_tables", ()):
        raise ValueError(f"--belief-model: {game_name} has no incomplete-information table (Table III is "
                         "Case 1's, the intersection)")
    if methods:
        unknown = [m for m in methods if m not in loaded]
        if unknown:
            raise ValueError(f"--belief-methods: no given model is {', '.join(unknown)} (given: "
                             f"{', '.join(sorted(loaded))})")
        loaded = {m: loaded[m] for m in methods}
    for method, oracles in loaded.items():
        missing = [",".join(p) for p in PAIRS if p not in oracles]
        if missing:
            raise ValueError(f"--belief-model: {method} has no model of type pair {', '.join(missing)}; Table III "
                             "needs all four of a method")
    order = {m: i for i, m in enumerate(PAPER_ORDER)}
    return game_name, dict(sorted(loaded.items(), key=lambda kv: (order.get(kv[0], len(order)), kv[0])))


def _table3(game_name: str, oracles_by_method: dict, settings: ReportSettings) -> Table:
    from evaluation.belief import BeliefSettings, table3
    from games.registry import make_game

    game = make_game(game_name)
    starts = settings.belief_starts
    if starts is None:
        starts = game.sample("gt", settings.belief_n, np.random.default_rng(settings.belief_seed))
    return table3_from_long(table3(game, oracles_by_method, starts, BeliefSettings()))


def _game(make_game, name: str, types: str):
    return make_game(name, **({"types": tuple(types.split(","))} if types != "-" else {}))


def figure_name(game, kind: str, types: str, label: str) -> str:
    """``<kind>_<prefix><types>_<label>.png``; ``<types>_`` left out for a game without types."""
    prefix = f"{game.name}_" if game.figure_prefix is None else game.figure_prefix
    return f"{kind}_{prefix}{'' if types == '-' else types.replace(',', '_') + '_'}{label}.png"


def _figures(client, runs, records, out: Path, scratch: Path, make_game) -> list[Path]:
    files: list[Path] = []
    cells: dict[tuple, dict[str, list[Record]]] = {}
    for r in records:
        if r.game_class is not None:
            cells.setdefault((r.game, r.types_key, r.label), {}).setdefault(method_label(r), []).append(r)
    for (game_name, types, label), by_method in sorted(cells.items()):
        game = _game(make_game, game_name, types)
        panels, gt_panel = [], None
        for method in sorted(by_method, key=method_key):
            rec = _pick(by_method[method])
            path = _download(client, rec.run_id, f"evaluation/{rec.test_key}/rollout.npz",
                             scratch / rec.run_id / rec.test_key)
            if path is None:
                continue
            a = dict(np.load(path))
            if gt_panel is None and "gt_x" in a:
                gt_panel = ("ground truth", {"x": a["gt_x"], "value": a["gt_value"], "t": a["gt_t"],
                                             "gt_collided": a["gt_collided"]})
            panels.append((pretty_method(method), a))
        if not panels:
            continue
        panels = ([gt_panel] if gt_panel else []) + panels
        if game.projection is not None:
            files.append(trajectory_panels(game, panels, out / figure_name(game, "trajectories", types, label),
                                           game.domains.get(label)))
        else:
            files.append(distance_panels(game, panels, out / figure_name(game, "distance", types, label)))
    # value curves: one figure per (game, types) over the representative model of each method
    by_gt: dict[tuple, dict[str, list[Record]]] = {}
    for r in records:
        if r.game_class is not None:
            by_gt.setdefault((r.game, r.types_key), {}).setdefault(method_label(r), []).append(r)
    for (game_name, types), by_method in sorted(by_gt.items()):
        game = _game(make_game, game_name, types)
        models = {}
        for method in sorted(by_method, key=method_key):
            rec = _pick(by_method[method])
            path = _download_model(client, rec.run_id, scratch / rec.run_id / "model")
            if path is not None:
                models[pretty_method(method)] = _load_module(path)
        if models:
            name = f"value_curves_{game_name}_{types.replace(',', '_')}.png"
            files.append(value_curve_figure(game, models, out / name))
    files += history_figures(client, runs, out)
    return files
