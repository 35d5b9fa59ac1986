"""Opening an MLflow tracking store safely: a reachability check that fails in seconds, and the reaper of
runs whose process died.

:func:`open_tracking_store` is what every nashlab command that reads or writes the store calls first:

* ``http(s)://`` stores: the client's retry back-off is bounded (``MLFLOW_HTTP_REQUEST_MAX_RETRIES`` and
  ``MLFLOW_HTTP_REQUEST_TIMEOUT`` get short defaults unless the user set them), and the server's
  ``/health`` endpoint is probed with a short timeout; an unreachable server is a ``ValueError`` starting
  with ``--tracking-uri:``;
* ``sqlite:///`` stores: the schema is created once under a file lock (:func:`initialise_tracking_store`);
* every store: RUNNING runs whose owner process is dead are marked FAILED (:func:`reap_dead_runs`).

A run's owner is recorded when it starts (:func:`owner_tags`): host name, boot time, pid and the process's
creation time (so a pid reused after the owner died is not mistaken for it), all read through psutil, so
the check means the same on Linux and macOS. Only runs owned on this host can be checked; others are left
alone.
"""

from __future__ import annotations

import logging
import os
import socket
import time
from pathlib import Path

log = logging.getLogger(__name__)

OWNER_HOST, OWNER_BOOT, OWNER_PID, OWNER_START = ("nashlab.owner.host", "nashlab.owner.boot_time", "nashlab.owner.pid",
                                                  "nashlab.owner.create_time")
FAILED_REASON = "nashlab.failed_reason"
#: tag of a run that tabulates others (a report, a study's parent run): their run ids, a JSON list
RUNS_TAG = "nashlab.runs"
PROBE_TIMEOUT_S = 3.0
#: the MLflow client's http retry settings nashlab uses unless the user set them (its defaults back off for minutes)
HTTP_DEFAULTS = {"MLFLOW_HTTP_REQUEST_MAX_RETRIES": "2", "MLFLOW_HTTP_REQUEST_TIMEOUT": "10",
                 "MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR": "1"}
#: seconds by which the process now holding an owner's pid must postdate the owner to count as another process.
#: psutil's creation times are wall-clock (1/100 s on Linux); the margin absorbs rounding and small clock
#: corrections, and only a later start counts, so a clock set back never fails a live owner
REUSE_MARGIN_S = 1.0


def _create_time(pid: int) -> float | None:
    """The process's creation time (seconds since the epoch); None if it is gone, a zombie (killed, not yet
    reaped by its parent) included, or not ours to look at."""
    import psutil

    try:
        proc = psutil.Process(pid)
        if proc.status() == psutil.STATUS_ZOMBIE:
            return None
        return proc.create_time()
    except (psutil.NoSuchProcess, psutil.AccessDenied):
        return None


def owner_tags(pid: int | None = None) -> dict[str, str]:
    """Tags that identify the process owning a run (this one by default). The boot time is for the reader: the
    creation time alone tells a pid reused after the owner died, across a reboot too."""
    import psutil

    pid = os.getpid() if pid is None else pid
    created = _create_time(pid)
    return {OWNER_HOST: socket.gethostname(), OWNER_BOOT: f"{psutil.boot_time():.0f}", OWNER_PID: str(pid),
            OWNER_START: "" if created is None else f"{created:.2f}"}


def owner_dead(tags: dict) -> str | None:
    """Why the owner recorded in ``tags`` is known to be dead (None: alive, or not checkable from here).

    Runs recorded before the creation time was (``nashlab.owner.start_ticks``) are judged by their pid alone."""
    import psutil

    if tags.get(OWNER_HOST) != socket.gethostname() or not tags.get(OWNER_PID):
        return None
    pid, host = int(tags[OWNER_PID]), tags[OWNER_HOST]
    try:
        proc = psutil.Process(pid)
        gone = proc.status() == psutil.STATUS_ZOMBIE  # killed, not yet reaped by its parent
        created = proc.create_time()
    except psutil.NoSuchProcess:
        gone = True
    except psutil.AccessDenied:  # the platform hides the process from us: not ours to judge
        return None
    if gone:
        return f"owner process {pid} on {host} died (no such process)"
    if tags.get(OWNER_START) and created > float(tags[OWNER_START]) + REUSE_MARGIN_S:
        return f"owner process {pid} on {host} died (its pid now belongs to another process)"
    return None


def reap_dead_runs(tracking_uri: str) -> list[str]:
    """Mark every RUNNING run whose owner process is dead FAILED, with the reason in ``nashlab.failed_reason``;
    returns their ids. A sqlite store that does not exist yet is left uncreated (nothing to reap)."""
    from mlflow.tracking import MlflowClient

    if tracking_uri.startswith("sqlite:///") and not Path(tracking_uri.removeprefix("sqlite:///")).exists():
        return []
    client = MlflowClient(tracking_uri=tracking_uri)
    experiments = [e.experiment_id for e in client.search_experiments()]
    reaped = []
    if not experiments:
        return reaped
    for run in client.search_runs(experiments, filter_string="attributes.status = 'RUNNING'", max_results=5000):
        reason = owner_dead(run.data.tags)
        if reason is None:
            continue
        client.set_tag(run.info.run_id, FAILED_REASON, f"{reason}; found by pid {os.getpid()} at "
                       f"{time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())}")
        client.set_terminated(run.info.run_id, "FAILED")
        log.warning("MLflow run %s was RUNNING but its %s: marked FAILED", run.info.run_id, reason)
        reaped.append(run.info.run_id)
    return reaped


def check_tracking_uri(tracking_uri: str) -> None:
    """Fail in seconds, with ``--tracking-uri: ...``, when an http(s) tracking server does not answer."""
    if not tracking_uri.startswith(("http://", "https://")):
        return
    import urllib.error
    import urllib.request

    for name, value in HTTP_DEFAULTS.items():
        os.environ.setdefault(name, value)
    url = tracking_uri.rstrip("/") + "/health"
    try:
        with urllib.request.urlopen(url, timeout=PROBE_TIMEOUT_S) as response:
            if response.status == 200:
                return
            problem = f"HTTP {response.status}"
    except urllib.error.HTTPError as exc:
        problem = f"HTTP {exc.code}"
    except (urllib.error.URLError, OSError) as exc:
        problem = str(getattr(exc, "reason", exc))
    raise ValueError(f"--tracking-uri: no MLflow server answers at {tracking_uri} ({url}: {problem}); start it "
                     "(mlflow server ...) or pass another --tracking-uri")


def open_tracking_store(tracking_uri: str) -> list[str]:
    """Check, initialise and clean a tracking store before a command uses it; returns the runs reaped."""
    from configs.workdir import initialise_tracking_store

    check_tracking_uri(tracking_uri)
    initialise_tracking_store(tracking_uri)
    return reap_dead_runs(tracking_uri)
