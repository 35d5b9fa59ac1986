"""The API's background work: preparing a submitted study's data and finishing it, in child processes.

``nashlab sweep``/``compare`` do these steps in the launching process (:func:`sweeps.runner.launch`). A study
submitted over HTTP has no launching process, so the API's :class:`Monitor` thread does them, reading what
is left to do from the stores every few seconds (a restarted API carries on where the last one stopped):

* **prepare** a study that records no datasets yet: generate (or find) its ground truth in the work
  directory, check the comparison's cells against it, record the datasets; workers can start then.
* **finish** a study whose trials are all done (or that was cancelled and has nothing running): the summary,
  Optuna's history and plots and, for a comparison, Table I under ``WORKDIR/studies/NAME/report/``, logged
  to the MLflow parent run, which is closed (FINISHED; KILLED when cancelled).
* **reap**: fail RUNNING trials whose worker died (on this host, or silent past the grace period) and retry them.

Both jobs run as ``python -m service.api_jobs JOB NAME`` child processes, not threads: ground-truth
generation is CPU-bound and the report loads torch, and the API process must stay light and quick. The
storage URL and tracking URI reach the child in its environment, not on its command line (``ps`` shows
command lines). A failed preparation is recorded in the study (``state: failed`` with the message).
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import threading
from pathlib import Path

from optuna.trial import TrialState

from service.api_views import ERROR_ATTR, FINISHED_ATTR, NotFound, Studies, View, record_error, utc_now
from sweeps import study as st
from sweeps.runner import CANCELLED_ATTR, DATASETS_ATTR, Stores, remaining

log = logging.getLogger(__name__)

ENV_STORAGE, ENV_WORKDIR, ENV_EXPERIMENT = "NASHLAB_STORAGE_URL", "NASHLAB_WORKDIR", "NASHLAB_EXPERIMENT"
#: a job that keeps dying without recording an outcome is started at most this often per API process
MAX_STARTS = 3


def due(studies: Studies, name: str, view: View | None = None) -> str | None:
    """The job a study needs now: ``prepare``, ``finish`` or None (from ``view``, else a new read)."""
    view = view if view is not None else studies.view(name, fresh=True)
    attrs = view.user_attrs
    if attrs.get(ERROR_ATTR) or attrs.get(FINISHED_ATTR):
        return None
    if DATASETS_ATTR not in attrs:
        return None if attrs.get(CANCELLED_ATTR) else "prepare"
    state, _ = studies.state(view, view.spec)
    if state == "finishing" or (state in ("cancelled", "failed") and not st.counts(view)["running"]):
        return "finish"
    return None


def _first_line(exc: BaseException) -> str:
    """``Type: first line of the message``, passwords masked (the log never holds a database password)."""
    return f"{type(exc).__name__}: {(st.mask(str(exc)).splitlines() or [''])[0]}"


class Monitor(threading.Thread):
    """Every ``interval`` seconds: reap dead workers' trials, start the jobs the studies need."""

    def __init__(self, studies: Studies, interval: float, jobs: int = 1):
        super().__init__(name="nashlab-monitor", daemon=True)
        self.studies, self.interval, self.jobs = studies, interval, jobs
        self.stopping = threading.Event()
        self.running: dict[str, subprocess.Popen] = {}
        self.starts: dict[tuple[str, str], int] = {}

    def run(self) -> None:
        while not self.stopping.is_set():
            try:
                self.tick()
            except Exception as exc:  # a storage hiccup must not end the monitor; the next tick retries
                log.error("monitor: %s", _first_line(exc))
            self.stopping.wait(self.interval)

    def stop(self) -> None:
        self.stopping.set()
        for proc in self.running.values():
            if proc.poll() is None:
                proc.terminate()

    def tick(self) -> None:
        for name in self.studies.names(submitted=True, fresh=True):
            try:
                self.look_after(name)
            except NotFound:  # deleted meanwhile
                continue
            except Exception as exc:  # one study's trouble must not stop the others being looked after
                log.error("monitor: study %s: %s", name, _first_line(exc))

    def look_after(self, name: str) -> None:
        # one read of the study decides everything (and answers the API's next status requests)
        view = self.studies.view(name, fresh=True)
        if DATASETS_ATTR in view.user_attrs:
            with self.studies.lock:
                # the view says whether anything runs; only then is the study itself loaded to reap (and retry)
                if view.get_trials(states=(TrialState.RUNNING,)):
                    study, _ = self.studies.load(name)
                    if st.reap(study, self.studies.storage, self.studies.stores.tracking_uri):
                        view = self.studies.view(name, fresh=True)
        proc = self.running.get(name)
        if proc is not None and proc.poll() is None:
            return
        job = due(self.studies, name, view)
        key = (name, job)
        if job is None or self.starts.get(key, 0) >= MAX_STARTS:
            return
        self.starts[key] = self.starts.get(key, 0) + 1
        self.running[name] = self.spawn(job, name)

    def spawn(self, job: str, name: str) -> subprocess.Popen:
        from sweeps.runner import die_with_parent

        stores = self.studies.stores
        env = {**os.environ, ENV_STORAGE: stores.storage_url, "MLFLOW_TRACKING_URI": stores.tracking_uri,
               ENV_WORKDIR: str(stores.workdir), ENV_EXPERIMENT: stores.experiment, "PYTHONUNBUFFERED": "1"}
        log.info("study %s: starting the %s job", name, job)
        return subprocess.Popen([sys.executable, "-m", "service.api_jobs", job, name, str(self.jobs)], env=env,
                                preexec_fn=die_with_parent)


# ------------------------------------------------------------------------------------ the jobs (child process)
def prepare(studies: Studies, name: str, jobs: int) -> None:
    from sweeps.runner import prepare_datasets

    study, spec = studies.load(name)
    stores = studies.stores
    try:
        datasets = prepare_datasets(spec, stores.workdir, jobs=jobs)
        if spec.kind == "comparison":
            from sweeps.compare import check_cells

            check_cells(spec, datasets)
    except Exception as exc:  # a refusal (ValueError) or a crash: either way the study cannot run as specified
        record_error(study, exc)
        raise
    study.set_user_attr(DATASETS_ATTR, datasets)


def finish(studies: Studies, name: str) -> None:
    from mlflow.tracking import MlflowClient

    from sweeps.parent import PARENT_ATTR, finish_parent_run
    from sweeps.runner import trials_summary
    from sweeps.tables import study_tables

    study, spec = studies.load(name)
    stores = studies.stores
    summary = trials_summary(study)
    files = study_tables(stores, spec, summary)
    runs = summary["mlflow_run_id"].dropna().tolist() if "mlflow_run_id" in summary else []
    done = not remaining(study, spec)
    parent = study.user_attrs[PARENT_ATTR]
    finish_parent_run(stores.tracking_uri, parent, study, summary, runs, done, extra=files)
    if not done:  # cancelled, or a sweep whose trials kept failing
        status = "KILLED" if study.user_attrs.get(CANCELLED_ATTR) else "FAILED"
        MlflowClient(tracking_uri=stores.tracking_uri).set_terminated(parent, status)
    study.set_user_attr(FINISHED_ATTR, utc_now())


def main(argv: list[str]) -> int:
    job, name, jobs = argv
    logging.basicConfig(level="INFO", format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    stores = Stores(Path(os.environ[ENV_WORKDIR]), os.environ[ENV_STORAGE],
                    os.environ["MLFLOW_TRACKING_URI"], os.environ[ENV_EXPERIMENT])
    studies = Studies(stores)
    try:
        if job == "prepare":
            prepare(studies, name, int(jobs))
        else:
            finish(studies, name)
    except ValueError as exc:
        log.error("study %s: %s refused: %s", name, job, st.mask(str(exc)))
        return 2
    log.info("study %s: %s done", name, job)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
