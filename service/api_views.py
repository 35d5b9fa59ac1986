"""What the HTTP API does with a study, without HTTP: admit a spec, create its study, describe it, cancel it.

Everything is read from and written to the stores (the Optuna storage and MLflow), never kept in the API
process beyond a short-lived snapshot, so a restarted API answers exactly as the one before. Nothing here
imports torch: specs are validated by :mod:`configs.sweep_spec` and :mod:`sweeps.space`, the same code the
CLI runs.

Reading: a study is read in one go (its attributes, directions and every trial: a :class:`View`) and every
answer about it (state, counts, best value, trial rows) is derived from that read in memory, once per read.
With ``max_age`` > 0 (the HTTP API: 1 s) a read is shared by the requests of the next ``max_age`` seconds
(:class:`Snapshots`): at most one read of a study is under way at a time, requests that arrive meanwhile
take the previous read (when it is at most ``2 * max_age`` old) or wait for the new one. What this API
process writes (a submission, a cancel) is read again at once; what others write shows within ``max_age``.

A study submitted here goes through these states (``state`` of :func:`describe`):
``preparing`` (its ground truth is being generated or found, see :mod:`service.api_jobs`), ``queued``
(ready; waiting for workers), ``running``, ``finishing`` (every trial done; its table and parent run are
being written), ``done``, ``cancelled`` (no new trial starts; running ones finish) or ``failed`` (the
preparation was refused: ``message`` says why).
"""

from __future__ import annotations

import dataclasses
import datetime
import logging
import math
import threading
import time
from collections.abc import Callable, Container
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import optuna
from optuna.study import StudyDirection
from optuna.trial import FrozenTrial, TrialState

from configs.sweep_spec import PRESET_KEY, ComparisonSpec, SweepSpec
from sweeps import study as st
from sweeps.parent import PARENT_ATTR
from sweeps.runner import CANCELLED_ATTR, DATASETS_ATTR, Stores, remaining, trials_summary

log = logging.getLogger(__name__)

#: study user attributes the API writes (besides the spec, the datasets, the parent run and ``cancelled``)
SUBMITTED_ATTR, EXPERIMENT_ID_ATTR, ERROR_ATTR, FINISHED_ATTR = ("submitted_at", "mlflow_experiment_id",
                                                                 "error", "finished_at")
#: config fields that hold file paths: a spec given to the API may not set them (datasets are described by
#: how they are generated and live in the work directory)
PATH_FIELDS = ("data.dataset", "data.validation_dataset")


class NotFound(LookupError):
    """No such study (HTTP 404)."""


class Conflict(ValueError):
    """A study of that name exists with another spec (HTTP 409)."""


class Unavailable(RuntimeError):
    """A store the API needs does not answer (HTTP 503)."""


@dataclass(frozen=True)
class Limits:
    """What one submitted spec may ask for."""

    max_trials: int = 500  # a sweep's trials, a comparison's cells
    max_starts: int = 20_000  # ground-truth starts of any one dataset of the spec


def utc_now() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


# ------------------------------------------------------------------------------------ admission
def _presets(spec) -> dict[str, str]:
    """``{field: preset name}`` of every base preset the spec names."""
    if isinstance(spec, ComparisonSpec):
        return {f"methods[{i}].preset": m.preset for i, m in enumerate(spec.methods)}
    out = {"base": spec.base}
    choice = spec.search_space.get(PRESET_KEY)
    if choice is not None:
        out.update({f"search_space.{PRESET_KEY}.values[{i}]": v for i, v in enumerate(choice.values)})
    out.update({f"preset_overrides.{k}": k for k in spec.preset_overrides})
    return out


def _override_keys(spec) -> dict[str, str]:
    """``{field: config path}`` of every config path the spec sets or searches."""
    if isinstance(spec, ComparisonSpec):
        return {f"methods[{i}].overrides.{k}": k for i, m in enumerate(spec.methods) for k in m.overrides}
    out = {f"overrides.{k}": k for k in spec.overrides}
    out.update({f"preset_overrides.{p}.{k}": k for p, o in spec.preset_overrides.items() for k in o})
    out.update({f"search_space.{k}": k for k in spec.search_space})
    return out


def admit(spec, limits: Limits, workdir: Path) -> None:
    """Refuse what the API does not run: presets that are not shipped (a preset name may be a YAML file's
    path on the CLI), file paths, and more trials or starts than ``limits`` allow. Then the checks the CLI
    makes before any trial: a sweep's search space against its base preset, a comparison's budget against
    every cell's preset."""
    from configs.loader import list_presets

    shipped = set(list_presets())
    for field, name in _presets(spec).items():
        if name not in shipped:
            raise ValueError(f"{field}: {name!r} is not a shipped preset; the API takes only shipped presets "
                             f"(files are not read), e.g. {sorted(shipped)[0]}")
    for field, key in _override_keys(spec).items():
        if key in PATH_FIELDS:
            raise ValueError(f"{field}: sets a file path, which the API does not take; describe the data with the "
                             f"spec's data/validation/tests sections (generated in the work directory)")
    total = len(spec.cells()) if isinstance(spec, ComparisonSpec) else spec.trials
    if total > limits.max_trials:
        what = "cells (methods x types x seeds)" if isinstance(spec, ComparisonSpec) else "trials"
        raise ValueError(f"{'seeds' if isinstance(spec, ComparisonSpec) else 'trials'}: {total} {what} exceed this "
                         f"API's limit of {limits.max_trials}; split the spec")
    sets = {"data": spec.data, "validation": spec.validation}
    if isinstance(spec, ComparisonSpec):
        sets.update({f"tests[{i}]": t for i, t in enumerate(spec.tests)})
    for field, dataset in sets.items():
        if dataset is not None and dataset.n > limits.max_starts:
            raise ValueError(f"{field}.n: {dataset.n} starts exceed this API's limit of {limits.max_starts}")
    if isinstance(spec, SweepSpec):
        from sweeps.space import check_space

        check_space(spec)
    else:
        from sweeps.compare import check_cells

        check_cells(spec, _planned_datasets(spec, workdir))


def _planned_datasets(spec: ComparisonSpec, workdir: Path) -> dict[str, str]:
    """Where the comparison's training and validation sets will be (the keys of
    :func:`sweeps.runner.prepare_datasets`): enough for :func:`sweeps.compare.check_cells`, which reads no file,
    to refuse a budget a cell's preset cannot take before the study exists and its ground truth is generated."""
    from sweeps.data import dataset_dir

    out = {}
    for types in spec.types or [""]:
        key = types or "-"
        out[f"data/{key}"] = str(dataset_dir(workdir, spec.game, types or None, spec.data))
        if spec.validation is not None:
            out[f"validation/{key}"] = str(dataset_dir(workdir, spec.game, types or None, spec.validation))
    return out


# ------------------------------------------------------------------------------------ reading
@dataclass(eq=False)
class View:
    """One read of a study: its user attributes, directions and trials, and its spec parsed.

    It stands in for the ``optuna.Study`` that the read-only helpers take (:func:`sweeps.study.counts`,
    :func:`sweeps.runner.remaining`, :func:`sweeps.runner.trials_summary`, the reading half of
    :func:`sweeps.study.reap`): ``study_name``, ``user_attrs``, ``directions``, ``get_trials``. ``memo``
    holds what is derived from it (computed once per read)."""

    study_name: str
    study_id: int
    user_attrs: dict[str, Any]
    directions: list[StudyDirection]
    trials: list[FrozenTrial]
    spec: SweepSpec | ComparisonSpec
    memo: dict[str, Any] = dataclasses.field(default_factory=dict)

    def get_trials(self, deepcopy: bool = False, states: Container[TrialState] | None = None) -> list[FrozenTrial]:
        if deepcopy:
            raise ValueError("deepcopy: a View's trials are a read-only snapshot; use deepcopy=False")
        return self.trials if states is None else [t for t in self.trials if t.state in states]

    def memoized(self, key: str, make: Callable[[], Any]) -> Any:
        """``make()``, computed once per read (two threads may both compute it: same value)."""
        try:
            return self.memo[key]
        except KeyError:
            value = self.memo[key] = make()
            return value


class _Flight:
    """One read under way; the requests that wait for it."""

    def __init__(self, started: float):
        self.started, self.done = started, threading.Event()
        self.value: Any = None
        self.error: BaseException | None = None


class Snapshots:
    """Values read from the stores, each shared for at most ``max_age`` seconds (0: every call reads).

    ``get(key, read)`` answers from the last read of ``key`` while it is at most ``max_age`` old; otherwise one
    caller reads (``read()``) and the callers that come meanwhile take the previous value (when at most
    ``2 * max_age`` old) or wait for that read. ``fresh=True`` always reads (after a write, or where the value
    decides what to do), and publishes what it read. ``reads`` counts the reads (for the log and tests)."""

    def __init__(self, max_age: float = 0.0):
        if max_age < 0:
            raise ValueError(f"max_age: {max_age}; give 0 or more seconds")
        self.max_age = max_age
        self.reads = 0
        self._lock = threading.Lock()
        self._values: dict[Any, tuple[float, Any]] = {}
        self._flights: dict[Any, _Flight] = {}

    def peek(self, key) -> Any | None:
        """The value of ``key`` if one at most ``max_age`` old is at hand (never reads)."""
        got = self._values.get(key)
        if got is None or self.max_age <= 0 or time.monotonic() - got[0] > self.max_age:
            return None
        return got[1]

    def get(self, key, read: Callable[[], Any], *, fresh: bool = False) -> Any:
        fresh = fresh or self.max_age <= 0
        with self._lock:
            now = time.monotonic()
            got = self._values.get(key)
            if not fresh and got is not None and now - got[0] <= self.max_age:
                return got[1]
            flight = None if fresh else self._flights.get(key)
            if flight is None:
                mine = _Flight(now)
                if not fresh:
                    self._flights[key] = mine
        if flight is not None:
            if got is not None and now - got[0] <= 2 * self.max_age:
                return got[1]
            flight.done.wait()
            if flight.error is not None:
                raise flight.error
            return flight.value
        try:
            mine.value = read()
            return mine.value
        except BaseException as exc:
            mine.error = exc
            raise
        finally:
            with self._lock:
                self.reads += 1
                if self._flights.get(key) is mine:
                    del self._flights[key]
                if mine.error is None:
                    current = self._values.get(key)
                    if current is None or current[0] <= mine.started:  # never replace a newer read
                        self._values[key] = (mine.started, mine.value)
                elif isinstance(mine.error, NotFound):
                    self._values.pop(key, None)
            mine.done.set()


def best(view: View) -> dict[str, Any]:
    """A sweep's best value and trial (one objective; ties: the lowest trial number, as Optuna's
    ``BaseStorage.get_best_trial``) or the size of its Pareto front (several: the complete trials no other
    complete trial dominates, Optuna's ``best_trials`` without constraints)."""
    out = {"best_value": None, "best_trial": None, "pareto_trials": None}
    complete = view.get_trials(states=(TrialState.COMPLETE,))
    if not isinstance(view.spec, SweepSpec) or not complete:
        return out
    if len(view.directions) == 1:
        sign = -1.0 if view.directions[0] == StudyDirection.MAXIMIZE else 1.0
        top = min(complete, key=lambda t: sign * t.value)
        return {**out, "best_value": top.value, "best_trial": top.number}
    signs = np.array([-1.0 if d == StudyDirection.MAXIMIZE else 1.0 for d in view.directions])
    loss = np.array([t.values for t in complete], dtype=float) * signs  # minimise every column
    no_worse = (loss[:, None, :] <= loss[None, :, :]).all(axis=2)  # [j, i]: j no worse than i everywhere
    better = (loss[:, None, :] < loss[None, :, :]).any(axis=2)
    dominated = (no_worse & better).any(axis=0)
    return {**out, "pareto_trials": int((~dominated).sum())}


class Studies:
    """The studies of one Optuna storage and MLflow tracking store, as the API sees them; reads shared for
    ``max_age`` seconds (see the module docstring; 0: every call reads the stores)."""

    def __init__(self, stores: Stores, limits: Limits = Limits(), max_age: float = 0.0):
        self.stores, self.limits = stores, limits
        self.storage = st.open_storage(stores.storage_url, stores.grace_period)
        self.snapshots = Snapshots(max_age)
        #: one enqueuer at a time in this process (enqueue_cells must not run twice at once on a study)
        self.lock = threading.Lock()
        self._specs: dict[str, tuple[dict, SweepSpec | ComparisonSpec]] = {}  # parsed once per recorded spec

    # -------------------------------------------------------------------------------- reading
    def _read_studies(self) -> list[tuple[str, str, bool]]:
        """``(name, kind, submitted)`` of nashlab's studies, in creation order."""
        return [(s.study_name, s.user_attrs.get("kind"), SUBMITTED_ATTR in s.user_attrs)
                for s in self.storage.get_all_studies() if s.user_attrs.get("spec") is not None]

    def names(self, kind: str | None = None, *, submitted: bool = False, fresh: bool = False) -> list[str]:
        """nashlab's studies (of ``kind``); with ``submitted``, only those submitted over HTTP (the monitor's:
        a study launched by ``nashlab sweep``/``compare`` is prepared and finished by its launcher)."""
        return [name for name, k, sub in self.snapshots.get("studies", self._read_studies, fresh=fresh)
                if kind in (None, k) and (not submitted or sub)]

    def peek_names(self, kind: str | None = None) -> list[str] | None:
        """:meth:`names` when a recent enough read is at hand, else None (never reads)."""
        got = self.snapshots.peek("studies")
        return None if got is None else [name for name, k, _ in got if kind in (None, k)]

    def _read(self, name: str) -> View:
        storage = self.storage
        try:
            study_id = storage.get_study_id_from_name(name)
        except KeyError:
            raise NotFound(f"name: no study named {name!r}") from None
        attrs = storage.get_study_user_attrs(study_id)
        raw = attrs.get("spec")
        if raw is None:
            raise NotFound(f"name: no study named {name!r}")
        known = self._specs.get(name)
        if known is None or known[0] != raw:
            from configs.sweep_spec import parse_spec

            known = self._specs[name] = (raw, parse_spec(raw))
        return View(name, study_id, attrs, storage.get_study_directions(study_id),
                    storage.get_all_trials(study_id, deepcopy=False), known[1])

    def view(self, name: str, kind: str | None = None, *, fresh: bool = False) -> View:
        """The study's last read (at most ``max_age`` old) or a new one; NotFound unless it is nashlab's (and of
        ``kind``)."""
        try:
            view = self.snapshots.get(("study", name), lambda: self._read(name), fresh=fresh)
        except NotFound:
            raise NotFound(f"name: no {kind or 'study'} named {name!r}") from None
        return self.check(view, kind)

    def peek(self, name: str, kind: str | None = None) -> View | None:
        """:meth:`view` when a recent enough read is at hand, else None (never reads)."""
        view = self.snapshots.peek(("study", name))
        return None if view is None else self.check(view, kind)

    @staticmethod
    def check(view: View, kind: str | None) -> View:
        if kind not in (None, view.spec.kind):
            raise NotFound(f"name: no {kind} named {view.study_name!r}")
        return view

    def load(self, name: str, kind: str | None = None) -> tuple[optuna.Study, SweepSpec | ComparisonSpec]:
        """The study itself, to write to (read from the storage now)."""
        if name not in self.names(kind, fresh=True):
            raise NotFound(f"name: no {kind or 'study'} named {name!r}")
        return st.load_study(name, self.storage)

    def state(self, study: optuna.Study | View, spec) -> tuple[str, str | None]:
        attrs = study.user_attrs
        if attrs.get(ERROR_ATTR):
            return "failed", attrs[ERROR_ATTR]
        if DATASETS_ATTR not in attrs:
            return ("cancelled" if attrs.get(CANCELLED_ATTR) else "preparing"), None
        if not remaining(study, spec):
            return ("done" if attrs.get(FINISHED_ATTR) else "finishing"), None
        if attrs.get(CANCELLED_ATTR):
            return "cancelled", None
        counts = st.counts(study)
        if isinstance(spec, SweepSpec) and counts["failed"] >= max(3, spec.trials) and not counts["running"]:
            return "failed", f"{counts['failed']} trials failed (see the failed MLflow runs' nashlab.error tags)"
        return ("running" if counts["running"] else "queued"), None

    def report_dir(self, name: str) -> Path:
        return self.stores.workdir / "studies" / name / "report"

    def summary(self, view: View) -> dict:
        """Name, kind, state, trial counts of one read (computed once per read)."""
        def make() -> dict:
            spec, attrs = view.spec, view.user_attrs
            state, message = self.state(view, spec)
            return {"name": view.study_name, "kind": spec.kind, "state": state, "message": message,
                    "total": len(spec.cells()) if isinstance(spec, ComparisonSpec) else spec.trials,
                    "trials": st.counts(view), "submitted_at": attrs.get(SUBMITTED_ATTR),
                    "cancelled_at": attrs.get(CANCELLED_ATTR)}
        return view.memoized("summary", make)

    def detail(self, view: View) -> dict:
        """:meth:`summary` and the best value, MLflow parent run, spec, Table I and report files (the report
        directory is read after the storage: a study the read shows done has its files written)."""
        def make() -> dict:
            report = self.report_dir(view.study_name)
            table = report / "table1.md"
            return {**self.summary(view), **best(view), "mlflow": self._mlflow(view.user_attrs),
                    "spec": view.user_attrs["spec"], "table": table.read_text() if table.is_file() else None,
                    "report_files": sorted(str(p.relative_to(report)) for p in report.rglob("*") if p.is_file())
                    if report.is_dir() else []}
        return view.memoized("detail", make)

    def describe(self, name: str, kind: str | None = None, *, full: bool = True, fresh: bool = False) -> dict:
        view = self.view(name, kind, fresh=fresh)
        return self.detail(view) if full else self.summary(view)

    def _mlflow(self, attrs: dict) -> dict:
        run, experiment = attrs.get(PARENT_ATTR), attrs.get(EXPERIMENT_ID_ATTR)
        uri = self.stores.tracking_uri
        url = None
        if run and experiment and uri.startswith(("http://", "https://")):
            url = st.mask(f"{uri.rstrip('/')}/#/experiments/{experiment}/runs/{run}")
        return {"experiment": self.stores.experiment, "experiment_id": experiment, "parent_run_id": run, "url": url}

    def trial_rows(self, view: View) -> list[dict]:
        """One row per trial that did work (computed once per read)."""
        def make() -> list[dict]:
            summary = trials_summary(view)
            rows = summary.astype(object).where(summary.notna(), None).to_dict("records")
            return [{k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()}
                    for row in rows]
        return view.memoized("trials", make)

    def trials(self, name: str, kind: str | None = None) -> list[dict]:
        return self.trial_rows(self.view(name, kind))

    # -------------------------------------------------------------------------------- writing
    def submit(self, spec, kind: str) -> tuple[dict, bool]:
        """Create the spec's study (with its spec, MLflow parent run and, for a comparison, its cells) or find
        the same one; ``(detail, created)``. Refused before anything is written when the spec is refused."""
        if spec.kind != kind:
            raise ValueError(f"kind: a {spec.kind} spec was sent to /{kind}s; send it to /{spec.kind}s")
        admit(spec, self.limits, self.stores.workdir)
        self._tracking_answers()
        with self.lock:
            existing = spec.name in [s.study_name for s in self.storage.get_all_studies()]
            if existing:
                attrs = optuna.load_study(study_name=spec.name, storage=self.storage).user_attrs
                if attrs.get("spec") is not None and SUBMITTED_ATTR not in attrs:
                    # its launcher enqueues its cells and owns its parent run; two enqueuers could duplicate cells
                    raise Conflict(f"name: {spec.name!r} was launched by nashlab "
                                   f"{'compare' if spec.kind == 'comparison' else 'sweep'}, not submitted here; "
                                   f"follow it with GET /{spec.kind}s/{spec.name}, or rename the spec")
                if attrs.get("spec") != st.spec_record(spec):
                    raise Conflict(f"name: a study named {spec.name!r} already exists with another spec; rename "
                                   f"the spec to start a new study")
            study = st.open_study(spec, self.storage)
            if not existing:
                study.set_user_attr(SUBMITTED_ATTR, utc_now())
            if not study.user_attrs.get(FINISHED_ATTR):  # a finished study's parent run stays closed
                self._parent_run(study, spec)
            if isinstance(spec, ComparisonSpec):
                st.enqueue_cells(study, spec.cells())
        log.info("%s %s: %s", spec.kind, spec.name, "found" if existing else "created")
        self.names(fresh=True)  # the listing shows it at once
        return self.describe(spec.name, kind, fresh=True), not existing

    def _tracking_answers(self) -> None:
        """Refuse (503) before creating a study whose parent run could not be created."""
        from configs.tracking_store import open_tracking_store

        try:
            open_tracking_store(self.stores.tracking_uri)
        except ValueError as exc:
            log.error("tracking store: %s", st.mask(str(exc)))
            raise Unavailable("tracking: the MLflow tracking store does not answer; nothing was created, try "
                              "again later (the API's log has the reason)") from None

    def _parent_run(self, study: optuna.Study, spec) -> None:
        from mlflow.tracking import MlflowClient

        from configs.tracking_store import OWNER_BOOT, OWNER_HOST, OWNER_PID, OWNER_START
        from sweeps.parent import ensure_parent_run

        run = ensure_parent_run(self.stores.tracking_uri, self.stores.experiment, study, spec,
                                    self.stores.workdir)
        client = MlflowClient(tracking_uri=self.stores.tracking_uri)
        # the API does not own the study's work: without an owner the parent run is not failed when the API
        # stops (the study goes on with its workers); the finishing job closes it
        for key in (OWNER_HOST, OWNER_BOOT, OWNER_PID, OWNER_START):
            client.delete_tag(run, key)
        if EXPERIMENT_ID_ATTR not in study.user_attrs:
            study.set_user_attr(EXPERIMENT_ID_ATTR, client.get_run(run).info.experiment_id)

    def cancel(self, name: str, kind: str) -> dict:
        study, _ = self.load(name, kind)
        if not study.user_attrs.get(CANCELLED_ATTR):
            study.set_user_attr(CANCELLED_ATTR, utc_now())
            log.info("%s %s: cancelled", kind, name)
        return self.describe(name, kind, fresh=True)


def record_error(study: optuna.Study, exc: BaseException) -> None:
    """Record why a study cannot go on (its ``failed`` state shows the message; never a traceback)."""
    study.set_user_attr(ERROR_ATTR, st.mask(str(exc))[:2000])

