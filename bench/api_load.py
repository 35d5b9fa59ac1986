"""API status latency while two workers train: the scale-out stack on loopback, 8 concurrent clients.

    python bench/api_load.py [--requests 200] [--clients 8] [--threads 1] [--steps 3000]

Sets up what ``tests/service/test_service_e2e.py`` runs (its helpers): fresh PostgreSQL databases for the
Optuna study and the MLflow backend store, ``mlflow server`` on a free loopback port, ``nashlab serve`` with
its monitor, a tiny comparison (SL and SSL, two seeds: four cells of ``--steps`` steps) submitted over HTTP,
and two ``nashlab worker`` processes. Once both workers train, it fires, from ``--clients`` concurrent
clients:

* ``--requests`` status requests (``GET /comparisons/NAME``, ``GET /comparisons``, ``GET /sweeps``,
  ``GET /comparisons/NAME/trials`` in turn), shuffled with a quarter as many ``GET /health`` requests (a
  baseline in the same load: one storage read per request, nothing derived from it);
* the same requests at a second API on the same stores started with ``--status-max-age 0`` (every answer
  read from the stores: the uncached path, the other baseline).

It prints, per endpoint and for the status requests together, how many were answered (200), p50/p95/max in
ms, each API's status p95 against its GET /health p95 and the API's status p95 against the uncached one's
(same run, same load), and whether the two workers were still training when the load ended. The absolute
milliseconds depend on what else the machine runs; the ratios are what carries over. The issue's target:
status p95 < 50 ms.
"""

from __future__ import annotations

import argparse
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

NAME = "bench-api"


def _spec(steps: int) -> dict:
    from tests.sweeps.conftest import shrink

    raw = shrink("compare-default", seeds=[0, 1], steps=steps).model_dump(mode="json")
    raw["methods"] = [m for m in raw["methods"] if m["label"] in ("SL", "SSL")]
    raw["name"] = NAME
    return raw


def _wait(api, until, what: str, timeout: float) -> dict:
    deadline = time.time() + timeout
    while True:
        status, detail = api.call("GET", f"/comparisons/{NAME}")
        if status != 200 or detail["state"] in ("failed", "cancelled", "done"):
            raise SystemExit(f"{NAME}: {status} {detail} while waiting for {what}")
        if until(detail):
            return detail
        if time.time() > deadline:
            raise SystemExit(f"{NAME}: still {detail['state']} {detail['trials']} after {timeout} s ({what})")
        time.sleep(0.5)


def _stats(seconds: list[float]) -> str:
    from tests.service.conftest import percentile

    ms = [1e3 * s for s in seconds]
    return (f"p50 {percentile(ms, 0.5):7.1f}  p95 {percentile(ms, 0.95):7.1f}  max {max(ms):7.1f}  "
            f"(mean {statistics.fmean(ms):.1f})")


def _report(title: str, results: list[tuple[str, int, float]], group) -> list[float]:
    """Print one phase per endpoint; the seconds of the answered status requests."""
    print(title)
    by: dict[str, list[tuple[int, float]]] = {}
    for path, status, seconds in results:
        by.setdefault(group(path), []).append((status, seconds))
    for endpoint, got in by.items():
        answered = sum(status == 200 for status, _ in got)
        print(f"  {endpoint:30s} {answered:4d}/{len(got):<4d} answered  {_stats([s for _, s in got])}")
    status = [(code, s) for path, code, s in results if group(path) != "GET /health"]
    answered = sum(code == 200 for code, _ in status)
    print(f"  {'status requests together':30s} {answered:4d}/{len(status):<4d} answered  "
          f"{_stats([s for _, s in status])}")
    if answered != len(status):
        raise SystemExit("some status requests were not answered 200")
    return [s for _, s in status]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--requests", type=int, default=200, help="status requests per API (default 200)")
    p.add_argument("--clients", type=int, default=8, help="concurrent clients (default 8)")
    p.add_argument("--threads", type=int, default=1, help="torch threads of each worker (default 1)")
    p.add_argument("--steps", type=int, default=3000,
                   help="training steps of each cell: enough that the workers still train when the load ends")
    args = p.parse_args(argv)

    from tests.conftest import fresh_postgres_database
    from tests.service.conftest import ROOT as REPO
    from tests.service.conftest import Server, fire, percentile, running_mlflow_server, worker_command, worker_env

    paths = [f"/comparisons/{NAME}", "/comparisons", "/sweeps", f"/comparisons/{NAME}/trials"]

    def group(path: str) -> str:
        return "GET " + path.replace(NAME, "{name}")

    with tempfile.TemporaryDirectory(prefix="nashlab-api-load-") as tmp, \
            fresh_postgres_database("nashlab_bench_optuna") as optuna_db, \
            fresh_postgres_database("nashlab_bench_mlflow") as mlflow_db:
        tmp = Path(tmp)
        storage, backend = (f"postgresql+psycopg://postgres@127.0.0.1:5432/{db}" for db in (optuna_db, mlflow_db))
        workdir = tmp / "work"
        servers: list[Server] = []
        workers: list[subprocess.Popen] = []
        with running_mlflow_server(backend, tmp) as tracking:
            try:
                stores = ("--storage", storage, "--tracking-uri", tracking)
                api = Server(workdir, *stores, "--monitor-seconds", "1").start()
                servers.append(api)
                status, detail = api.call("POST", "/comparisons", _spec(args.steps))
                if status != 201:
                    raise SystemExit(f"submit: {status} {detail}")
                t0 = time.time()
                _wait(api, lambda d: d["state"] == "queued", "the monitor to prepare the ground truth", 600)
                print(f"stack up, ground truth prepared in {time.time() - t0:.0f} s; starting two workers")
                command = worker_command(storage, NAME, tracking, workdir, args.threads)
                workers = [subprocess.Popen(command, cwd=REPO, env=worker_env(), stdout=open(tmp / f"w{i}.log", "w"),
                                            stderr=subprocess.STDOUT) for i in range(2)]
                uncached = Server(workdir, *stores, "--status-max-age", "0").start()  # monitor off
                servers.append(uncached)
                _wait(api, lambda d: d["trials"]["running"] == 2, "both workers to train", 300)

                n = args.requests
                status_paths = [paths[i % len(paths)] for i in range(n)]
                mixed = status_paths + ["/health"] * max(1, n // 4)
                random.Random(0).shuffle(mixed)
                for server in servers:  # warm up: the first answer of each route builds its models
                    fire(server.base, paths + ["/health"], clients=1)
                t1 = time.perf_counter()
                cached = fire(api.base, mixed, args.clients)
                t2 = time.perf_counter()
                plain = fire(uncached.base, mixed, args.clients)
                t3 = time.perf_counter()
                _status, after = api.call("GET", f"/comparisons/{NAME}")
            finally:
                for proc in workers:
                    if proc.poll() is None:
                        proc.kill()
                        proc.wait(timeout=30)
                for server in servers:
                    server.stop()

    print(f"\n{n} status requests from {args.clients} clients, two workers training "
          f"({after['trials']['running']} trials running when the load ended; {after['trials']['complete']} "
          f"complete)\n")
    phases = []
    for title, results in ((f"the API (status answers at most 1 s old), {t2 - t1:.1f} s:", cached),
                           (f"the uncached API (--status-max-age 0: every answer read from the stores), "
                            f"{t3 - t2:.1f} s:", plain)):
        status = _report(("\n" if phases else "") + title, results, group)
        health = [s for path, _code, s in results if path == "/health"]
        phases.append((percentile(status, 0.95), percentile(health, 0.95)))
    (p95, health), (p95_slow, health_slow) = phases
    print(f"\nstatus p95 {1e3 * p95:.1f} ms (target < 50 ms): {p95 / health:.2f}x GET /health's p95 in the same "
          f"load ({p95_slow / health_slow:.2f}x uncached), {p95 / p95_slow:.3f}x the uncached API's p95 "
          f"({1e3 * p95_slow:.1f} ms)")
    if after["trials"]["running"] < 2:
        print("warning: fewer than two workers were training when the load ended; raise --steps")
    return 0


if __name__ == "__main__":
    sys.exit(main())
