"""The README's scale-out recipe end to end, shrunk: fresh PostgreSQL databases (Optuna, MLflow), ``mlflow
server`` with served artifacts on a free loopback port, ``nashlab serve``, a comparison submitted over HTTP,
two ``nashlab worker`` processes, the API killed (``kill -9``) and restarted while they run, then the
comparison done with Table I in the answer and its artifacts served by the MLflow server.
"""

from __future__ import annotations

import random
import subprocess
import time

import pytest

from tests.service.conftest import ROOT, fire, percentile, worker_command, worker_env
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


#: p95 bounds of the status load below. The issue's 50 ms target is for bench/api_load.py (status p95 23 to
#: 49 ms there, at load averages of 4 to 6.5 on this 2-core machine, which other sessions share). Here the API
#: has just been restarted and pytest runs beside whatever else the machine runs (17 to 80 ms measured), so
#: the bound is 3x the worse: a neighbour's burst does not fail it, while the API before its reads were shared
#: (p95 427 to 629 ms in the bench, 433 ms here) would. Reading the stores per request again, even once per
#: request (p95 211 to 294 ms in the bench with --status-max-age 0), is caught by the ratio, which the
#: machine's load moves far less: a status answer must cost less than GET /health's single storage read in
#: the same load (measured 0.24x to 0.38x in the bench, 0.31x and 0.38x here; 1.9x to 2.3x with --status-max-age 0,
#: 3.2x to 6.2x before).
STATUS_P95_BOUND_S = 0.250
STATUS_TO_HEALTH_P95 = 1.0


@pytest.mark.slow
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

    worker = worker_command(databases[0], "e2e", mlflow_server, workdir)
    workers = [subprocess.Popen(worker, cwd=ROOT, env=worker_env(), stdout=open(tmp_path / f"worker{i}.log", "w"),
                                stderr=subprocess.STDOUT) for i in range(2)]
    try:
        before = _wait(api, "e2e", ("running", "finishing", "done"), timeout=300)
        api.kill()  # kill -9 of the API while the workers train: they do not need it
        api = serve(*args, workdir=workdir)
        status, after = api.call("GET", "/comparisons/e2e")
        assert status == 200
        # the same study from the stores: what cannot change is equal, and no trial went missing
        steady = ("name", "kind", "spec", "mlflow", "total", "submitted_at")
        assert {k: after.get(k) for k in steady} == {k: before.get(k) for k in steady}
        assert sum(after["trials"].values()) >= sum(before["trials"].values())
        assert after["trials"]["complete"] >= before["trials"]["complete"]
        # 200 status requests from 8 concurrent clients while the workers train, 50 GET /health among them (the
        # baseline: one storage read each): every one answered
        paths = [("/comparisons/e2e", "/comparisons", "/comparisons/e2e/trials")[i % 3] for i in range(200)]
        paths += ["/health"] * 50
        random.Random(0).shuffle(paths)
        results = fire(api.base, paths, clients=8)
        assert [status for _, status, _ in results] == [200] * 250
        p95, health = (percentile([s for path, _, s in results if (path == "/health") == baseline], 0.95)
                       for baseline in (False, True))
        print(f"API status requests while two workers train: 200 answered, p95 {1e3 * p95:.1f} ms "
              f"({p95 / health:.2f}x GET /health's p95, {1e3 * health:.1f} ms)")
        assert p95 < STATUS_P95_BOUND_S and p95 < STATUS_TO_HEALTH_P95 * health, \
            f"status p95 {1e3 * p95:.1f} ms, GET /health p95 {1e3 * health:.1f} ms"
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
