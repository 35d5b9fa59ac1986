"""Run records: one evaluated MLflow run on one test set, as the tables and figures read it.

Inputs are the runs that ``nashlab evaluate`` logged to (metrics ``eval/KEY/<name>``, tag
``eval/KEY/label``, artifacts ``evaluation/KEY/rollout.npz``, where ``KEY`` names the test set, see
:func:`evaluation.run.test_set_key`) and the training runs' own identity (game, types, method, activation,
boundary norm, seed: its ``nashlab.*`` tags, :meth:`configs.identity.RunIdentity.from_tags`). One
:class:`Record` is one run evaluated on one test set (``label`` = the test set's domain, ``gt`` or ``xp``;
two test sets of one domain are two records of that label).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from configs.identity import RunIdentity
from evaluation.metrics import Rate, count_key
from evaluation.models import parse_types
from games.registry import GAMES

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
    #: the test set's key in the run's metric names and artifact paths (default: the label)
    test_key: str | None = None
    #: the label of the comparison method whose cell the run is (tag ``nashlab.cell``, ``LABEL|types|seed``);
    #: None outside comparisons
    cell: str | None = None

    def __post_init__(self):
        self.test_key = self.test_key or self.label

    @property
    def types_key(self) -> str:
        return ",".join(self.types) if self.types else "-"

    @property
    def game_class(self):
        """The registered game class of the run's game (``None``: a game this installation does not know)."""
        return GAMES.get(self.game) if self.game else None

    @property
    def paper_tables(self) -> tuple[str, ...]:
        """The paper's tables the run's game fills (its ``paper_tables``; none for unknown games)."""
        return tuple(getattr(self.game_class, "paper_tables", ()))

    def rate(self, name: str) -> Rate | None:
        count, n = self.metrics.get(count_key(name)), self.metrics.get("n_starts")
        if count is None or n is None:
            return None
        return Rate.from_counts(int(round(count)), int(round(n)))


def _activation(value) -> str | None:
    if value is None:
        return None
    v = str(value).lower()
    # one name for the SIREN activation, the registry's (``network.activation: sine``), which the tables order and
    # look the paper's numbers up by
    return "sine" if v in ("sine", "sin", "siren") else v


def records_from_runs(runs) -> list[Record]:
    """Records of MLflow ``Run`` objects (only runs with ``eval/...`` metrics contribute)."""
    out = []
    for run in runs:
        by_key: dict[str, dict] = {}
        for name, value in run.data.metrics.items():
            m = _EVAL_KEY.match(name)
            if m:
                by_key.setdefault(m.group(1), {})[m.group(2)] = value
        if not by_key:
            continue
        tags = run.data.tags
        ident = RunIdentity.from_tags(tags)  # None: a run nashlab did not train; the test set names game, types
        game = ident.game if ident else tags.get("eval/game")
        types = ident.types if ident else (parse_types(tags["eval/types"]) if tags.get("eval/types") else None)
        for key, metrics in sorted(by_key.items()):
            label = tags.get(f"eval/{key}/label", key)
            out.append(Record(run_id=run.info.run_id, label=label, test_key=key, game=game, types=types,
                              method=ident.method_label if ident else None,
                              activation=_activation(ident.activation) if ident else None,
                              boundary_norm=ident.boundary_norm.upper() if ident and ident.boundary_norm else None,
                              seed=str(ident.seed) if ident else None, metrics=metrics, run_name=run.info.run_name,
                              cell=tags.get("nashlab.cell", "").split("|")[0] or None))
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
