"""A worker: pull the trials of one study (``--study``) or of every launched study (``--all``) until none is
left, through storage outages and dead colleagues.

The worker asks for, runs and tells each trial itself rather than through ``study.optimize``, because:

* its heartbeat (RDB stores) must outlive a storage outage: Optuna's heartbeat thread ends at the first
  failed beat, after which the trial would be declared stale and run twice;
* the result is told :func:`~sweeps.study.durable`-ly: a trial that finishes while PostgreSQL restarts
  keeps its result;
* a failed trial is retried (same settings, at most ``MAX_RETRY`` times) by the worker that ran it; a dead
  worker's trial by whoever reaps it first (every worker reaps before each trial and while it waits);
* the worker, not the sampler, decides when a study is over: the grid sampler's own stop, which only
  ``study.optimize`` can take, is left out (:func:`sweeps.study.tell`).

:func:`work` is the supervisor: after a storage error it reconnects and restarts the loop, logging the
storage's own message, and gives up after ``patience`` seconds of outage; the trial it was running when the
storage went away is failed and retried once the storage is back. A worker with nothing to start while
trials run elsewhere waits for them (they may fail and come back); with ``wait`` it also waits for new work.
"""

from __future__ import annotations

import logging
import threading
import time
import warnings
from dataclasses import dataclass

import optuna
from optuna.trial import TrialState

from configs.sweep_spec import ComparisonSpec
from sweeps import study as st
from sweeps.parent import PARENT_ATTR
from sweeps.runner import CANCELLED_ATTR, DATASETS_ATTR, Stores, too_many_failures

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class WorkerOptions:
    threads: int | None = None  # torch threads
    device: str = "cpu"  # torch device of the evaluation
    max_trials: int | None = None  # stop after this many trials (None: when nothing is left)
    poll_seconds: float = 5.0  # between looks at the studies while waiting
    patience: float = 600.0  # seconds of storage outage before the worker gives up
    #: --study X: wait for X to be submitted and launched (then end with it); --all: wait for new studies forever
    wait: bool = False


class StorageUnavailable(ValueError):
    """The storage stayed unreachable for the worker's patience (the CLI's one-line error, exit 2)."""


class Heartbeat:
    """A trial's heartbeat thread that keeps beating through storage errors (RDB stores; else nothing)."""

    def __init__(self, storage, trial_id: int):
        self.storage, self.trial_id = storage, trial_id
        self.interval = st.heartbeats_every(storage)
        self.stopping = threading.Event()
        self.thread = threading.Thread(target=self._beat, name=f"heartbeat-{trial_id}", daemon=True)

    def _beat(self) -> None:
        failing = False
        while True:
            try:
                self.storage.record_heartbeat(self.trial_id)
                if failing:
                    log.info("heartbeat of trial id %d: storage reachable again", self.trial_id)
                failing = False
            except Exception as exc:  # a restarting database: keep beating, the trial goes on
                if not failing:
                    log.error("heartbeat of trial id %d: %s", self.trial_id, st.first_line(exc))
                failing = True
            if self.stopping.wait(self.interval):
                return

    def __enter__(self) -> Heartbeat:
        if self.interval:
            self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stopping.set()
        if self.thread.is_alive():
            self.thread.join()


def next_action(study: optuna.Study, spec) -> str:
    """``run`` (a trial can start), ``wait`` (none can, but some run elsewhere and may come back) or ``done``."""
    if study.user_attrs.get(CANCELLED_ATTR):  # read from the storage every time
        return "done"
    c = st.counts(study)
    if isinstance(spec, ComparisonSpec):
        return "run" if c["waiting"] else "wait" if c["running"] else "done"
    if too_many_failures(study, spec):
        return "done"
    if c["waiting"] or c["complete"] + c["pruned"] + c["running"] < spec.trials:
        return "run"
    return "wait" if c["running"] else "done"


class _Loop:
    """The worker loop; its state (what ran, the trial in hand) survives the supervisor's restarts."""

    def __init__(self, stores: Stores, study_name: str | None, options: WorkerOptions):
        self.stores, self.study_name, self.options = stores, study_name, options
        self.ran = 0
        self.in_hand: tuple[str, int] | None = None  # (study, trial id) being run when the storage failed
        self.last_ok = time.monotonic()
        self.connected = False  # once: a later failure to connect is an outage, the first one a wrong --storage

    def run(self) -> int:
        storage = st.open_storage(self.stores.storage_url, self.stores.grace_period)
        self.connected = True
        studies: dict[str, tuple[optuna.Study, object]] = {}
        self._settle(storage)
        while self.options.max_trials is None or self.ran < self.options.max_trials:
            actions = {}
            for name in self._names(storage):
                if name not in studies:
                    studies[name] = st.load_study(name, storage)
                study, spec = studies[name]
                if not self._launched(study):
                    actions[name] = "wait" if self.options.wait else "done"
                    continue
                st.reap(study, storage, self.stores.tracking_uri)
                actions[name] = next_action(study, spec)
                if actions[name] == "run":
                    self._run_one(study, spec, storage)
                    break
            self.last_ok = time.monotonic()
            if "run" in actions.values():
                continue
            if self._done(actions):
                return self.ran
            time.sleep(self.options.poll_seconds)
        return self.ran

    def _names(self, storage) -> list[str]:
        names = sorted(s.study_name for s in storage.get_all_studies() if "spec" in s.user_attrs)
        if self.study_name is None:
            return names
        if self.study_name in names:
            return [self.study_name]
        if self.options.wait:  # not submitted yet
            return []
        raise ValueError(f"--study: no study named {self.study_name!r} in this storage")

    def _done(self, actions: dict[str, str]) -> bool:
        """Nothing ran this round (``actions``: study name -> "run"|"wait"|"done"): is the work over? Never for
        a service worker; not while a study awaits its launch or, with ``--wait``, while none is submitted."""
        if self._forever() or "wait" in actions.values():
            return False
        return bool(actions) or not self.options.wait

    def _forever(self) -> bool:
        """``--all --wait``: a service worker that waits for new studies (``--study X --wait`` ends with X)."""
        return self.study_name is None and self.options.wait

    def _launched(self, study: optuna.Study) -> bool:
        attrs = study.user_attrs
        if DATASETS_ATTR in attrs and PARENT_ATTR in attrs:
            return True
        if self.study_name is not None and not self.options.wait:
            raise ValueError(f"--study: {study.study_name} has not been launched (no data, no parent run); start it "
                             f"with nashlab sweep/compare or submit it to the API first (or pass --wait)")
        return False

    def _settle(self, storage) -> None:
        """Fail and retry the trial that was running when the storage went away (its result is gone)."""
        if self.in_hand is None:
            return
        name, trial_id = self.in_hand
        study, _ = st.load_study(name, storage)
        trial = storage.get_trial(trial_id)
        if trial.state == TrialState.RUNNING:
            st.fail_and_retry(study, storage, trial, "its worker lost the storage while running it",
                              self.stores.tracking_uri)
        self.in_hand = None

    def _run_one(self, study: optuna.Study, spec, storage) -> None:
        from configs.tracking_store import check_tracking_uri
        from sweeps.objective import TrialContext, run_trial

        check_tracking_uri(self.stores.tracking_uri)  # a tracking server gone: stop here, in seconds, saying so
        attrs = study.user_attrs
        ctx = TrialContext(self.stores.workdir, self.stores.tracking_uri, self.stores.experiment, attrs[DATASETS_ATTR],
                           attrs[PARENT_ATTR], self.options.device, patience=self.options.patience)
        with warnings.catch_warnings():
            # Optuna says heartbeats are meant for study.optimize, whose thread beats for the trial; here the
            # worker's own Heartbeat does, through storage outages (the module docstring says why)
            warnings.filterwarnings("ignore", message="Heartbeat of storage is supposed to be used with Study.optimize")
            trial = st.ask(study, spec)
        self.in_hand = (study.study_name, trial._trial_id)
        started = time.monotonic()
        log.info("study %s: trial %d started%s", study.study_name, trial.number,
                 f" (cell {trial.user_attrs['slot']})" if "slot" in trial.user_attrs else "")
        state, value, failure = TrialState.FAIL, None, None
        with Heartbeat(storage, trial._trial_id):
            try:
                value, state = run_trial(trial, spec, ctx), TrialState.COMPLETE
            except optuna.TrialPruned as exc:
                state = TrialState.PRUNED
                log.info("study %s: trial %d pruned: %s", study.study_name, trial.number, exc)
            except optuna.exceptions.UpdateFinishedTrialError:
                pass  # a reaper failed it while this worker was silent: _tell() says so and drops the result
            except Exception as exc:
                if st.storage_error(exc):
                    raise  # the supervisor reconnects, then _settle() fails and retries this trial
                failure = st.first_line(exc)
                log.error("study %s: trial %d failed: %s", study.study_name, trial.number, failure, exc_info=True)
        self._tell(study, storage, trial, state, value, failure)
        self.in_hand = None
        self.ran += 1
        log.info("study %s: trial %d %s in %.0f s", study.study_name, trial.number, state.name.lower(),
                 time.monotonic() - started)

    def _tell(self, study, storage, trial, state, value, failure) -> None:
        patience = self.options.patience
        now = st.durable(lambda: storage.get_trial(trial._trial_id), "reading a trial", patience)
        if now.state.is_finished():  # a reaper failed it meanwhile (a heartbeat lost too long) and retried it
            log.warning("study %s: trial %d was failed meanwhile (%s); its result is dropped", study.study_name,
                        trial.number, now.user_attrs.get("failure", "by a reaper"))
            return
        if failure is not None:
            st.durable(lambda: storage.set_trial_user_attr(trial._trial_id, "failure", failure), "recording a failure",
                       patience)
        st.durable(lambda: st.tell(study, trial, value, state), f"recording trial {trial.number}", patience)
        if state == TrialState.FAIL:
            st.durable(lambda: st.retry(study, storage.get_trial(trial._trial_id)), "retrying a trial", patience)


def work(stores: Stores, study_name: str | None, options: WorkerOptions = WorkerOptions()) -> int:
    """Pull and run trials of ``study_name`` (None: every launched study) until none is left; how many ran.

    The supervisor: a storage error restarts the loop on a new connection (backoff 1 s to 30 s), for at most
    ``options.patience`` seconds of outage; then :class:`StorageUnavailable`."""
    if options.threads:
        import torch

        torch.set_num_threads(options.threads)
    loop = _Loop(stores, study_name, options)
    delay, last_ok = 1.0, loop.last_ok
    while True:
        try:
            return loop.run()
        except Exception as exc:
            if not st.storage_error(exc) or not loop.connected:
                raise
            if loop.last_ok != last_ok:  # it worked since the last outage: a new outage, backoff from 1 s
                delay, last_ok = 1.0, loop.last_ok
            down = time.monotonic() - loop.last_ok
            if down > options.patience:
                raise StorageUnavailable(f"--storage: {st.mask(stores.storage_url)} unreachable for {down:.0f} s "
                                         f"({st.first_line(exc)}); giving up") from None
            log.error("worker: storage error: %s; restarting the worker loop in %.0f s", st.first_line(exc), delay)
            time.sleep(delay)
            delay = min(2 * delay, 30.0)
