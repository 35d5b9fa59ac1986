"""Where studies live, how they are opened, resumed and filled with cells, and who owns a running trial.

Storage (``--storage``):

* the embedded default, ``journal:<workdir>/optuna/journal.log``: Optuna's journal file store, safe for
  several local worker processes (SQLite is not: with several processes it ran enqueued trials twice);
* ``postgresql+psycopg://user@host/db``: Optuna's RDB store for workers on many machines, with heartbeats
  (a trial whose worker stops beating is failed after the grace period) and failed-trial retry. Its schema
  is created once, under a PostgreSQL advisory lock, so workers starting together do not race.

Every trial records its owner (host, boot, pid, process creation time, as an MLflow run does). :func:`reap`
fails the RUNNING trials whose owner on this host is gone, and (RDB stores) those whose heartbeat stopped
for the grace period, whatever host they ran on; each failed trial is retried once by whoever failed it
(:func:`retry`: same cell or same params, at most ``MAX_RETRY`` times, re-created by Optuna's
``RetryHeartbeatStaleTrialCallback``), so the launcher, every worker and the API's monitor can all reap
without duplicating a retry: only the process whose state change wins retries. A storage outage
(PostgreSQL restarting) is :func:`storage_error`; :func:`durable` retries a write until the storage is back,
so a finished trial's result is never lost to one.
"""

from __future__ import annotations

import copy
import datetime
import json
import logging
import re
import time
import warnings
from pathlib import Path

import numpy as np
import optuna
from optuna.trial import TrialState

from configs.sweep_spec import ComparisonSpec, SweepSpec
from configs.tracking_store import OWNER_HOST, OWNER_PID, owner_dead

log = logging.getLogger(__name__)

JOURNAL_PREFIX = "journal:"
#: seconds before a trial whose heartbeat stopped counts as stale (RDB stores); heartbeats come 4x as often
GRACE_PERIOD = 90
#: a failed trial is retried with the same params at most this often
MAX_RETRY = 2
#: a trial records its owner within milliseconds of starting; one still without an owner this long is orphaned
OWNERLESS_S = 60
_ADVISORY_LOCK = 0x6E6173686C6162  # "nashlab"
_PASSWORD = re.compile(r"(://[^:/@]+:)[^@]*@")


def mask(url: str) -> str:
    """``url`` with any password replaced by ``***`` (for logs and API answers)."""
    return _PASSWORD.sub(r"\1***@", str(url))


def default_storage(workdir: Path) -> str:
    return f"{JOURNAL_PREFIX}{Path(workdir) / 'optuna' / 'journal.log'}"


def _journal(path: Path):
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend, JournalFileOpenLock

    path.parent.mkdir(parents=True, exist_ok=True)
    return JournalStorage(JournalFileBackend(str(path), lock_obj=JournalFileOpenLock(str(path))))


class StorageUnreachable(ValueError):
    """The storage server does not accept connections (a wrong ``--storage``, or a server down)."""


def heartbeat_interval(grace_period: int) -> int:
    return max(1, int(grace_period) // 4)


def _rdb_storage(url: str, **kwargs):
    from optuna.storages import RDBStorage

    # heartbeats are how a killed worker's trial is found (sweeps/worker.py); Optuna still calls the argument
    # experimental and says so on every worker's console, about a choice the user did not make
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*heartbeat_interval",
                                category=optuna.exceptions.ExperimentalWarning)
        return RDBStorage(url, **kwargs)


def _rdb(url: str, grace_period: int):
    # no heartbeat_stale_trial_callback: reap() fails stale trials itself (see _stale_ids) and retries them as
    # it retries every failed trial (retry())
    kwargs = dict(engine_kwargs={"pool_pre_ping": True}, heartbeat_interval=heartbeat_interval(grace_period),
                  grace_period=int(grace_period))
    if not url.startswith("postgresql"):
        return _rdb_storage(url, **kwargs)
    import psycopg

    plain = re.sub(r"^postgresql\+\w+://", "postgresql://", url)
    try:
        with psycopg.connect(plain, connect_timeout=5) as conn:
            conn.execute("SELECT pg_advisory_lock(%s)", (_ADVISORY_LOCK,))
            try:
                return _rdb_storage(url, **kwargs)
            finally:
                conn.execute("SELECT pg_advisory_unlock(%s)", (_ADVISORY_LOCK,))
    except psycopg.OperationalError as exc:
        raise StorageUnreachable(f"--storage: cannot reach {mask(url)} ({str(exc).strip().splitlines()[0]})") from None


def open_storage(url: str, grace_period: int = GRACE_PERIOD):
    """The Optuna storage behind ``url`` (see the module docstring); ``grace_period``: seconds without a
    heartbeat before a RUNNING trial is stale (RDB stores; ``--grace-period``)."""
    url = str(url)
    if not isinstance(grace_period, int) or grace_period < 2:
        raise ValueError(f"--grace-period: {grace_period!r} is not a whole number of seconds >= 2")
    if url.startswith(JOURNAL_PREFIX):
        return _journal(Path(url.removeprefix(JOURNAL_PREFIX)))
    if url.startswith("sqlite"):
        raise ValueError("--storage: SQLite breaks with several worker processes; use the default journal file "
                         "(leave --storage out) or postgresql+psycopg://USER@HOST/DB")
    if re.match(r"^(postgresql|mysql)(\+\w+)?://", url):
        return _rdb(url, grace_period)
    raise ValueError(f"--storage: {mask(url)} is not a storage URL; use journal:PATH or postgresql+psycopg://USER@HOST/DB")


# ------------------------------------------------------------------------------------ studies
def _sampler(spec, seed: int | None = None):
    if isinstance(spec, ComparisonSpec):  # every cell is enqueued with its own settings: nothing to sample
        return optuna.samplers.RandomSampler(seed=0)
    name, seed = spec.sampler.name, spec.sampler.seed if seed is None else seed
    if name == "grid":
        return optuna.samplers.GridSampler(spec.grid(), seed=seed)
    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    if name == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed)
    return optuna.samplers.TPESampler(seed=seed)


def trial_seed(seed: int, number: int) -> int:
    """The sampler seed of trial ``number`` of a study seeded ``seed``."""
    return int(np.random.SeedSequence([seed, number]).generate_state(1)[0])


def ask(study: optuna.Study, spec) -> optuna.Trial:
    """A new trial of ``study`` whose samples are drawn with a seed of its own, ``trial_seed(sampler.seed,
    number)``. A sampler seeded once per process draws the same sequence in every process: two workers (or a
    relaunch) of one study then proposed the same configurations, trial for trial (hl-time-to-quality,
    2026-12-24: trials 1 and 3, 2 and 4, 5 and 6 identical). Seeded per trial, each sample is a function of
    the study's history and the trial's number, whoever draws it. A grid sampler keeps its own: it takes a grid
    point no other trial holds."""
    trial = study.ask()
    if isinstance(spec, SweepSpec) and spec.sampler.seed is not None and spec.sampler.name != "grid":
        study.sampler = _sampler(spec, trial_seed(spec.sampler.seed, trial.number))  # what trial.suggest_* use
    return trial


def _pruner(spec):
    if isinstance(spec, SweepSpec) and spec.pruner.name == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=spec.pruner.startup_trials)
    if isinstance(spec, SweepSpec) and spec.pruner.name == "threshold":
        return optuna.pruners.ThresholdPruner(upper=spec.pruner.upper)
    return optuna.pruners.NopPruner()


def spec_record(spec) -> dict:
    return json.loads(spec.model_dump_json())


def _current_form(recorded: dict) -> dict:
    """A recorded spec as the current models write it (fields added since, with their defaults, filled in)."""
    from configs.sweep_spec import parse_spec

    try:
        return spec_record(parse_spec(recorded))
    except ValueError:  # no longer valid: compared as recorded, so the refusal names what differs
        return recorded


def _check_same_spec(name: str, recorded: dict, wanted: dict, seeds_field: str | None) -> None:
    """Refuse ``wanted`` for the study ``name`` that records ``recorded``, unless they are the same spec or the same
    comparison grown: more methods (every recorded one kept unchanged) and, with ``seeds_field`` (the flag that
    chose the seeds, named in the refusal), more seeds. A comparison's cell is its slot (method|types|seed), so
    the cells it holds stay valid and only the new ones run."""
    if recorded == wanted:
        return
    recorded = _current_form(recorded)
    if recorded == wanted:  # recorded before a field with a default was added
        return
    differ = sorted(k for k in set(recorded) | set(wanted) if recorded.get(k) != wanted.get(k))
    growable = {"methods"} | ({"seeds"} if seeds_field else set())
    if wanted.get("kind") == "comparison" and set(differ) <= growable:
        if "seeds" in differ and not set(recorded["seeds"]) <= set(wanted["seeds"]):
            had = recorded["seeds"]
            raise ValueError(f"{seeds_field}: study {name!r} already holds the cells of seeds {had}; give them all "
                             f"(e.g. {seeds_field} {max(had) + 1}: more seeds add cells, fewer would leave finished "
                             f"ones out), or rename the spec to start a new study")
        if "methods" in differ:
            dropped = [m["label"] for m in recorded["methods"] if m not in wanted["methods"]]
            if dropped:
                raise ValueError(f"methods: study {name!r} already holds the cells of {', '.join(dropped)}, which "
                                 f"this spec drops or changes; keep every method as it was (methods may only be "
                                 f"added), or rename the spec to start a new study")
        return
    raise ValueError(f"spec: study {name!r} already exists with another spec (differs in: "
                     f"{', '.join(differ)}); rename the spec to start a new study")


def check_study(spec: SweepSpec | ComparisonSpec, storage, seeds_field: str | None = None) -> None:
    """What :func:`open_study` would refuse, refused without creating or changing anything."""
    found = next((s for s in storage.get_all_studies() if s.study_name == spec.name), None)
    recorded = found.user_attrs.get("spec") if found is not None else None
    if recorded is not None:
        _check_same_spec(spec.name, recorded, spec_record(spec), seeds_field)


def open_study(spec: SweepSpec | ComparisonSpec, storage, seeds_field: str | None = None) -> optuna.Study:
    """Create the spec's study or load the existing one of that name (refused if its spec differs).

    A comparison may come back with more methods (the spec edited, every earlier method unchanged) and, with
    ``seeds_field``, more seeds (``nashlab paper --seeds N``): its study records the new spec and gains the new
    cells, the cells it has keep their trials (a cell is its slot, method|types|seed, whatever the others);
    dropped or changed methods and fewer seeds are refused."""
    directions = [o.direction for o in spec.objectives] if isinstance(spec, SweepSpec) else ["minimize"]
    study = optuna.create_study(storage=storage, study_name=spec.name, load_if_exists=True,
                                directions=directions, sampler=_sampler(spec), pruner=_pruner(spec))
    recorded, wanted = study.user_attrs.get("spec"), spec_record(spec)
    if recorded is None:
        study.set_user_attr("spec", wanted)
        study.set_user_attr("kind", spec.kind)
    elif recorded != wanted:
        _check_same_spec(spec.name, recorded, wanted, seeds_field)
        study.set_user_attr("spec", wanted)  # more seeds: what its workers and the API read
    return study


def load_study(name: str, storage) -> tuple[optuna.Study, SweepSpec | ComparisonSpec]:
    """An existing study and its spec (as recorded when it was created)."""
    from configs.sweep_spec import parse_spec

    try:
        study = optuna.load_study(study_name=name, storage=storage, sampler=None)
    except KeyError:
        raise ValueError(f"--study: no study named {name!r} in this storage") from None
    raw = study.user_attrs.get("spec")
    if raw is None:
        raise ValueError(f"--study: {name!r} was not created by nashlab (it records no spec)")
    spec = parse_spec(raw)
    return optuna.load_study(study_name=name, storage=storage, sampler=_sampler(spec), pruner=_pruner(spec)), spec


# ------------------------------------------------------------------------------------ owners
# A trial's owner is recorded as the same tags an MLflow run's owner is (configs.tracking_store.owner_tags),
# in the trial's user attribute ``owner``, and judged by the same check.


def heartbeats_every(storage) -> int | None:
    """Seconds between a running trial's heartbeats in ``storage`` (an RDB store, or a study's cached view
    of one); None for a store without heartbeats (the journal file)."""
    interval = getattr(storage, "get_heartbeat_interval", None)
    return interval() if interval is not None else None


def _stale_ids(study: optuna.Study, storage) -> set[int]:
    """Trial ids whose heartbeat stopped for the grace period (RDB stores with heartbeats; else empty).

    Not Optuna's ``fail_stale_trials``, which fails these trials itself: a finished trial takes no more
    attributes, so the reason (whose heartbeat, for how long) could not be written on it, and the trial's
    MLflow run would stay RUNNING. :func:`reap` writes the reason, then fails, then retries, as for a dead owner
    (a check Optuna has no counterpart of: it works on the journal store too, and finds a local worker's death
    at once rather than after the grace period). The stale ids themselves are the storage's own answer."""
    if heartbeats_every(storage) is None:
        return set()
    return set(storage._get_stale_trial_ids(study._study_id))


def _why_dead(trial, stale: set[int], now: datetime.datetime, grace: int | None) -> str | None:
    owner = trial.user_attrs.get("owner")
    if owner:
        dead = owner_dead(owner)
        if dead:
            return dead
    elif trial.datetime_start and (now - trial.datetime_start).total_seconds() > OWNERLESS_S:
        return f"no worker claimed it within {OWNERLESS_S} s of its start (its worker died at once)"
    if trial._trial_id in stale:
        where = f"pid {owner.get(OWNER_PID)} on {owner.get(OWNER_HOST)}" if owner else "its worker"
        return f"no heartbeat from {where} for {grace} s (the worker was killed, hung or lost the storage)"
    return None


def reap(study: optuna.Study, storage, tracking_uri: str | None = None) -> list[int]:
    """Fail the RUNNING trials whose worker is gone and retry each (:func:`retry`); the trial numbers failed.

    Gone: its owner process on this host died, or (RDB) its heartbeat stopped for the grace period. With
    ``tracking_uri``, the dead attempt's MLflow run is marked FAILED with the reason, so the UI agrees."""
    stale = _stale_ids(study, storage)
    grace = getattr(storage, "grace_period", None)
    now = datetime.datetime.now()
    failed = []
    for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        why = _why_dead(trial, stale, now, grace)
        if why is not None and fail_and_retry(study, storage, trial, why, tracking_uri):
            failed.append(trial.number)
    return failed


def fail_and_retry(study: optuna.Study, storage, trial, why: str, tracking_uri: str | None = None) -> bool:
    """Fail a RUNNING trial for ``why``, retry it (:func:`retry`) and mark its MLflow run FAILED; True when this
    process's FAIL transition won (only then is it retried, so a trial is never retried twice)."""
    from optuna.exceptions import UpdateFinishedTrialError

    try:
        storage.set_trial_user_attr(trial._trial_id, "failure", why)
        if not storage.set_trial_state_values(trial._trial_id, TrialState.FAIL):
            return False
    except UpdateFinishedTrialError:  # another reaper (or the worker itself) finished it first
        return False
    log.warning("study %s: trial %d failed: %s", study.study_name, trial.number, why)
    retry(study, storage.get_trial(trial._trial_id))
    run_id = trial.user_attrs.get("mlflow_run_id")
    if tracking_uri and run_id:
        _fail_run(tracking_uri, run_id, why)
    return True


def _fail_run(tracking_uri: str, run_id: str, why: str) -> None:
    from mlflow.tracking import MlflowClient

    from configs.tracking_store import FAILED_REASON

    try:
        client = MlflowClient(tracking_uri=tracking_uri)
        # FINISHED too: a trial killed while evaluating has a finished training run, and the UI must not show
        # a failed attempt as a finished run beside its retry
        if client.get_run(run_id).info.status != "FAILED":
            client.set_tag(run_id, FAILED_REASON, why)
            client.set_terminated(run_id, "FAILED")
    except Exception as exc:  # the trial is failed and retried either way; the run is reaped by its owner check
        log.warning("MLflow run %s of a dead trial not marked FAILED: %s", run_id, str(exc).splitlines()[0])


def retry(study: optuna.Study, trial) -> bool:
    """Enqueue a failed trial again with the same settings (a comparison's cell, a sweep trial's params), at
    most ``MAX_RETRY`` times; True when enqueued. Call it only from the process that failed the trial.

    Optuna's ``RetryHeartbeatStaleTrialCallback`` re-creates it (WAITING, with its params and distributions,
    its sampler's attributes, a grid point's included, and Optuna's ``retry_history``); it is handed a copy
    whose user attributes are the ones a retry carries: the cell, ``attempt`` and ``retry_of``, not the dead
    attempt's owner, MLflow run, results or failure. ``attempt`` also counts the cell's earlier trials the
    launcher enqueued again (:func:`enqueue_cells`), which Optuna's history does not see, so the limit is
    checked here as well; a surplus trial (no work found) is never retried."""
    attempt = int(trial.user_attrs.get("attempt", 1))
    if attempt > MAX_RETRY or trial.user_attrs.get("surplus"):
        return False
    cell = trial.user_attrs.get("cell")
    if cell is None and not trial.params:
        return False
    again = copy.deepcopy(trial)  # the callback extends the trial's retry history in place
    again.user_attrs = {**({"slot": cell["slot"], "cell": cell} if cell is not None else {}),
                        "attempt": attempt + 1, "retry_of": trial.number}
    _retry_callback()(study, again)
    log.warning("study %s: trial %d (attempt %d) retried with the same settings", study.study_name, trial.number,
                attempt)
    return True


def _retry_callback():
    from optuna.storages import RetryHeartbeatStaleTrialCallback

    with warnings.catch_warnings():  # Optuna calls it experimental, on the console of every process that retries
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return RetryHeartbeatStaleTrialCallback(max_retry=MAX_RETRY)


def tell(study: optuna.Study, trial, values, state: TrialState) -> None:
    """``study.tell`` of an ask-and-tell worker (``skip_if_finished``: a retried write finds it told).

    ``GridSampler.after_trial`` calls ``study.stop()`` once every grid point has been taken, which only
    ``study.optimize`` can honour; told outside it, Optuna documents that ``tell`` raises ``RuntimeError`` after
    the last grid point, the trial's state already written (tell writes it whatever the sampler does). A
    worker decides itself when a study is over (its trial counts, and a retry may still be waiting), so that
    one error is dropped once the trial is seen finished; any other goes on."""
    try:
        study.tell(trial, values, state=state, skip_if_finished=True)
    except RuntimeError as exc:
        grid_stop = isinstance(study.sampler, optuna.samplers.GridSampler) and "Study.stop" in str(exc)
        if not (grid_stop and study._storage.get_trial(trial._trial_id).state.is_finished()):
            raise
        log.debug("study %s: trial %d told; the grid sampler's stop left to the worker", study.study_name,
                  trial.number)


# ------------------------------------------------------------------------------------ outages
def storage_error(exc: BaseException) -> bool:
    """True for a failure of the storage itself (a lost connection, a restarting server), not of a trial."""
    from optuna.exceptions import StorageInternalError
    from sqlalchemy.exc import SQLAlchemyError

    return isinstance(exc, (StorageInternalError, SQLAlchemyError, StorageUnreachable))


def durable(write, what: str, patience: float = 600.0, first_delay: float = 1.0):
    """``write()``, retried while the storage is unreachable (backoff up to 30 s) for at most ``patience``
    seconds; the storage's own error is logged once per outage and raised when patience runs out."""
    delay, began = first_delay, time.monotonic()
    while True:
        try:
            return write()
        except Exception as exc:
            if not storage_error(exc) or time.monotonic() - began > patience:
                raise
            if delay == first_delay:
                log.error("storage unreachable while %s: %s; retrying for up to %.0f s", what, first_line(exc),
                          patience)
            time.sleep(delay)
            delay = min(2 * delay, 30.0)


def first_line(exc: BaseException) -> str:
    """``Type: first line`` of an exception and of its cause (the driver's own message), passwords masked."""
    text = f"{type(exc).__name__}: {(str(exc).splitlines() or [''])[0]}"
    cause = exc.__cause__ or exc.__context__
    if cause is not None and str(cause).strip():
        text += f" ({type(cause).__name__}: {str(cause).strip().splitlines()[0]})"
    return mask(text)


# ------------------------------------------------------------------------------------ cells
def enqueue_cells(study: optuna.Study, cells: list[dict], max_attempts: int | None = None) -> int:
    """Enqueue every cell that has no COMPLETE, RUNNING or WAITING trial yet; returns how many.

    Called from the launching process only, so concurrent workers never duplicate a cell. A cell whose trials
    all failed is enqueued again (a retry with the same settings), unless it already had ``max_attempts``."""
    states: dict[str, list[TrialState]] = {}
    for trial in study.get_trials(deepcopy=False):
        slot = trial.user_attrs.get("slot")
        if slot:
            states.setdefault(slot, []).append(trial.state)
    live = (TrialState.COMPLETE, TrialState.RUNNING, TrialState.WAITING)
    added = 0
    for cell in cells:
        tried = states.get(cell["slot"], [])
        if any(s in live for s in tried) or (max_attempts is not None and len(tried) >= max_attempts):
            continue
        study.enqueue_trial({}, user_attrs={"slot": cell["slot"], "cell": cell, "attempt": len(tried) + 1})
        added += 1
    return added


def counts(study: optuna.Study) -> dict[str, int]:
    """Trials by state: waiting, running, complete, pruned, failed (surplus and unslotted ones left out)."""
    out = {"waiting": 0, "running": 0, "complete": 0, "pruned": 0, "failed": 0}
    names = {TrialState.WAITING: "waiting", TrialState.RUNNING: "running", TrialState.COMPLETE: "complete",
             TrialState.PRUNED: "pruned", TrialState.FAIL: "failed"}
    for trial in study.get_trials(deepcopy=False):
        if trial.user_attrs.get("surplus"):
            continue
        if trial.state in names:
            out[names[trial.state]] += 1
    return out
