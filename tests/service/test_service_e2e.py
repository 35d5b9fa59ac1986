"""The README's scale-out recipe end to end, shrunk: fresh PostgreSQL databases (Optuna, MLflow), ``mlflow
server`` with served artifacts on a free loopback port, ``nashlab serve``, a comparison submitted over HTTP,
two ``nashlab worker`` processes, the API killed (``kill -9``) and restarted while they run, then the
comparison done with Table I in the answer and its artifacts served by the MLflow server.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

from tests.service.conftest import ROOT
from tests.sweeps.conftest import shrink


def _wait(server, name, states, timeout):
    deadline = time.time() + timeout
    while time.time() < deadline:
        status, detail = server.call("GET", f"/comparisons/{name}")
        assert status == 200, detail
        if detail["state"] in states:
            return detail
        assert detail["state"] not in ("failed", "cancelled"), detail
        time.sleep(1)
    raise AssertionError(f"{name} still {detail['state']} after {timeout} s: {server.output()[-3000:]}")


def _status_latencies(api, name, clients: int = 8, each: int = 25) -> list[float]:
    """Seconds of ``clients x each`` detail requests from concurrent clients, sorted; every one answered 200."""
    from concurrent.futures import ThreadPoolExecutor

    def one(_):
        started = time.perf_counter()
        status, _detail = api.call("GET", f"/comparisons/{name}")
        assert status == 200
        return time.perf_counter() - started

    with ThreadPoolExecutor(clients) as pool:
        return sorted(pool.map(one, range(clients * each)))


def test_the_scale_out_recipe_runs_a_comparison_submitted_over_http(serve, databases, mlflow_server, tmp_path):
    from mlflow.tracking import MlflowClient

    raw = shrink("compare-default", seeds=[0, 1]).model_dump(mode="json")
    raw["methods"] = [m for m in raw["methods"] if m["label"] in ("SL", "SSL")]
    raw["name"] = "e2e"
    workdir = tmp_path / "work"
    args = ("--storage", databases[0], "--tracking-uri", mlflow_server, "--monitor-seconds", "1")
    api = serve(*args, workdir=workdir)
    status, detail = api.call("POST", "/comparisons", raw)
    assert status == 201 and detail["total"] == 4, detail
    assert detail["mlflow"]["url"].startswith(f"{mlflow_server}/#/experiments/")
    _wait(api, "e2e", ("queued",), timeout=300)  # the monitor prepared the ground truth

    env = {**os.environ, "PYTHONPATH": str(ROOT), "MLFLOW_DISABLE_TELEMETRY": "true"}
    worker = [sys.executable, "-m", "service.cli", "worker", "--storage", databases[0], "--study", "e2e",
              "--tracking-uri", mlflow_server, "--workdir", str(workdir), "--threads", "1"]
    workers = [subprocess.Popen(worker, cwd=ROOT, env=env, stdout=open(tmp_path / f"worker{i}.log", "w"),
                                stderr=subprocess.STDOUT) for i in range(2)]
    try:
        _wait(api, "e2e", ("running", "finishing", "done"), timeout=300)
        api.kill()  # kill -9 of the API while the workers train: they do not need it
        api = serve(*args, workdir=workdir)
        latencies = _status_latencies(api, "e2e")
        print(f"API status requests while two workers train: {len(latencies)} answered, p95 "
              f"{1e3 * latencies[int(0.95 * len(latencies)) - 1]:.1f} ms")
        for proc in workers:
            assert proc.wait(timeout=600) == 0, (tmp_path / "worker0.log").read_text()[-3000:]
    finally:
        for proc in workers:
            if proc.poll() is None:
                proc.kill()
    done = _wait(api, "e2e", ("done",), timeout=300)
    assert done["trials"] == {"waiting": 0, "running": 0, "complete": 4, "pruned": 0, "failed": 0}
    assert done["table"] and "| X_GT | (a,a) |" in done["table"] and "table1.md" in done["report_files"]
    status, rows = api.call("GET", "/comparisons/e2e/trials")
    assert status == 200 and sorted(r["cell"] for r in rows) == sorted(c["slot"] for c in
                                                                       shrink("compare-default",
                                                                              seeds=[0, 1]).cells()
                                                                       if c["method"] in ("SL", "SSL"))
    client = MlflowClient(tracking_uri=mlflow_server)
    parent = client.get_run(done["mlflow"]["parent_run_id"])
    assert parent.info.status == "FINISHED"
    assert {"summary.csv", "table1.md"} <= {a.path for a in client.list_artifacts(parent.info.run_id)}
    assert parent.info.artifact_uri.startswith("mlflow-artifacts:")  # served through the server
    children = client.search_runs([parent.info.experiment_id],
                                  f"tags.mlflow.parentRunId = '{parent.info.run_id}'")
    assert sorted(r.info.status for r in children) == ["FINISHED"] * 4
    assert api.call("GET", "/comparisons/e2e") == (200, done)  # nothing of it lived in the API process
