"""Where studies live, how they are opened, resumed and filled with cells, and who owns a running trial.

Storage (``--storage``):

* the embedded default, ``journal:<workdir>/optuna/journal.log``: Optuna's journal file store, safe for
  several local worker processes (SQLite is not: with several processes it ran enqueued trials twice);
* ``postgresql+psycopg://user@host/db``: Optuna's RDB store for workers on many machines, with heartbeats
  (a trial whose worker stops beating is failed after the grace period) and failed-trial retry. Its schema
  is created once, under a PostgreSQL advisory lock, so workers starting together do not race.

A journal store has no heartbeats: a trial records its owner (host, boot, pid, process start time, as an
MLflow run does), and :func:`reap` fails the RUNNING trials whose owner is gone (on this host), so their
cells run again.
"""

from __future__ import annotations

import datetime
import json
import logging
import re
from pathlib import Path

import optuna
from optuna.trial import TrialState

from configs.sweep_spec import ComparisonSpec, SweepSpec
from configs.tracking_store import owner_dead

log = logging.getLogger(__name__)

JOURNAL_PREFIX = "journal:"
#: seconds between heartbeats and before a silent trial counts as stale (RDB stores)
HEARTBEAT_INTERVAL, GRACE_PERIOD = 20, 90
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


def _rdb(url: str):
    from optuna.storages import RDBStorage, RetryHeartbeatStaleTrialCallback

    kwargs = dict(engine_kwargs={"pool_pre_ping": True}, heartbeat_interval=HEARTBEAT_INTERVAL,
                  grace_period=GRACE_PERIOD,
                  heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(max_retry=MAX_RETRY))
    if not url.startswith("postgresql"):
        return RDBStorage(url, **kwargs)
    import psycopg

    plain = re.sub(r"^postgresql\+\w+://", "postgresql://", url)
    try:
        with psycopg.connect(plain, connect_timeout=5) as conn:
            conn.execute("SELECT pg_advisory_lock(%s)", (_ADVISORY_LOCK,))
            try:
                return RDBStorage(url, **kwargs)
            finally:
                conn.execute("SELECT pg_advisory_unlock(%s)", (_ADVISORY_LOCK,))
    except psycopg.OperationalError as exc:
        raise ValueError(f"--storage: cannot reach {mask(url)} ({str(exc).strip().splitlines()[0]})") from None


def open_storage(url: str):
    """The Optuna storage behind ``url`` (see the module docstring)."""
    url = str(url)
    if url.startswith(JOURNAL_PREFIX):
        return _journal(Path(url.removeprefix(JOURNAL_PREFIX)))
    if url.startswith("sqlite"):
        raise ValueError("--storage: SQLite breaks with several worker processes; use the default journal file "
                         "(leave --storage out) or postgresql+psycopg://USER@HOST/DB")
    if re.match(r"^(postgresql|mysql)(\+\w+)?://", url):
        return _rdb(url)
    raise ValueError(f"--storage: {mask(url)} is not a storage URL; use journal:PATH or postgresql+psycopg://USER@HOST/DB")


# ------------------------------------------------------------------------------------ studies
def _sampler(spec):
    if isinstance(spec, ComparisonSpec):  # every cell is enqueued with its own settings: nothing to sample
        return optuna.samplers.RandomSampler(seed=0)
    name, seed = spec.sampler.name, spec.sampler.seed
    if name == "grid":
        return optuna.samplers.GridSampler(spec.grid(), seed=seed)
    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    if name == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed)
    return optuna.samplers.TPESampler(seed=seed)


def _pruner(spec):
    if isinstance(spec, SweepSpec) and spec.pruner.name == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=spec.pruner.startup_trials)
    if isinstance(spec, SweepSpec) and spec.pruner.name == "threshold":
        return optuna.pruners.ThresholdPruner(upper=spec.pruner.upper)
    return optuna.pruners.NopPruner()


def spec_record(spec) -> dict:
    return json.loads(spec.model_dump_json())


def open_study(spec: SweepSpec | ComparisonSpec, storage) -> optuna.Study:
    """Create the spec's study or load the existing one of that name (refused if its spec differs)."""
    directions = [o.direction for o in spec.objectives] if isinstance(spec, SweepSpec) else ["minimize"]
    study = optuna.create_study(storage=storage, study_name=spec.name, load_if_exists=True,
                                directions=directions, sampler=_sampler(spec), pruner=_pruner(spec))
    recorded, wanted = study.user_attrs.get("spec"), spec_record(spec)
    if recorded is None:
        study.set_user_attr("spec", wanted)
        study.set_user_attr("kind", spec.kind)
    elif recorded != wanted:
        differ = sorted(k for k in set(recorded) | set(wanted) if recorded.get(k) != wanted.get(k))
        raise ValueError(f"spec: study {spec.name!r} already exists with another spec (differs in: "
                         f"{', '.join(differ)}); rename the spec to start a new study")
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


def reap(study: optuna.Study, storage) -> list[int]:
    """Fail RUNNING trials whose owner process on this host is gone; the trial numbers failed."""
    study_id = storage.get_study_id_from_name(study.study_name)
    failed = []
    now = datetime.datetime.now()
    for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        owner = trial.user_attrs.get("owner")
        dead = owner_dead(owner) if owner else None
        if owner is None and trial.datetime_start and (now - trial.datetime_start).total_seconds() > OWNERLESS_S:
            dead = f"no worker claimed it within {OWNERLESS_S} s of its start (its worker died at once)"
        if dead:
            trial_id = storage.get_trial_id_from_study_id_trial_number(study_id, trial.number)
            storage.set_trial_user_attr(trial_id, "failure", dead)
            storage.set_trial_state_values(trial_id, TrialState.FAIL)
            failed.append(trial.number)
    if failed:
        log.warning("study %s: failed trials %s whose worker process died", study.study_name, failed)
    return failed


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
