"""The HTTP API over real HTTP: submitting, listing, following, cancelling; restarts lose nothing; no torch.

The API runs as ``nashlab serve`` in its own process (monitor off: nothing here generates ground truth or
trains). The stores are read back directly (Optuna journal, MLflow sqlite) to check what the API wrote.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import yaml

from tests.service.conftest import ROOT, study_names, tiny_comparison, tiny_sweep


def test_a_comparison_submitted_as_yaml_is_created_with_its_spec_parent_run_and_cells(serve, tmp_path):
    from mlflow.tracking import MlflowClient

    server = serve()
    status, detail = server.call("POST", "/comparisons", yaml.safe_dump(tiny_comparison()),
                                 content_type="application/yaml")
    assert status == 201, detail
    assert detail["state"] == "preparing" and detail["total"] == 4
    assert detail["trials"] == {"waiting": 4, "running": 0, "complete": 0, "pruned": 0, "failed": 0}
    assert detail["spec"]["methods"][1]["label"] == "VH" and detail["table"] is None
    run = MlflowClient(tracking_uri=f"sqlite:///{server.workdir / 'mlflow.db'}").get_run(
        detail["mlflow"]["parent_run_id"])
    assert run.data.tags["nashlab.role"] == "study" and run.data.tags["nashlab.study"] == "cmp-tiny"
    assert run.info.experiment_id == detail["mlflow"]["experiment_id"]
    assert "nashlab.owner.pid" not in run.data.tags  # the API owns no work: its exit must not fail the run
    assert study_names(server.workdir) == ["cmp-tiny"]

    # the same spec again (JSON this time): found, nothing added; another spec under the name: 409
    status, again = server.call("POST", "/comparisons", tiny_comparison())
    assert status == 200 and again["trials"]["waiting"] == 4
    status, error = server.call("POST", "/comparisons", tiny_comparison(seeds=[0, 1, 2]))
    assert status == 409 and error["detail"].startswith("name: a study named 'cmp-tiny' already exists")

    status, listing = server.call("GET", "/comparisons")
    assert status == 200 and [s["name"] for s in listing["studies"]] == ["cmp-tiny"]
    assert server.call("GET", "/sweeps") == (200, {"studies": []})
    assert server.call("GET", "/comparisons/cmp-tiny/trials") == (200, [])  # waiting trials are not rows yet
    status, error = server.call("GET", "/sweeps/cmp-tiny")
    assert status == 404 and error["detail"] == "name: no sweep named 'cmp-tiny'"


def test_a_sweep_is_checked_against_its_base_preset_and_created(serve):
    server = serve()
    bad = tiny_sweep(search_space={"network.widht": {"kind": "choice", "values": [16, 32]}})
    status, error = server.call("POST", "/sweeps", bad)
    assert status == 422 and error["detail"].startswith("search_space.network.widht:"), error
    assert study_names(server.workdir) == []
    status, detail = server.call("POST", "/sweeps", tiny_sweep())
    assert status == 201 and detail["kind"] == "sweep" and detail["total"] == 3
    assert detail["best_value"] is None and detail["trials"]["waiting"] == 0
    status, error = server.call("POST", "/sweeps", tiny_comparison(name="other"))
    assert status == 422 and error["detail"].startswith("kind:"), error


@pytest.mark.slow
def test_a_study_launched_by_the_cli_is_shown_but_not_taken_over(serve):
    """``nashlab compare`` opens its study first (as here); its launcher enqueues the cells, not the API."""
    from configs.sweep_spec import parse_spec
    from sweeps.study import default_storage, open_storage, open_study

    server = serve()
    open_study(parse_spec(tiny_comparison("by-cli")), open_storage(default_storage(server.workdir)))
    status, error = server.call("POST", "/comparisons", tiny_comparison("by-cli"))
    assert status == 409 and error["detail"].startswith("name: 'by-cli' was launched by nashlab compare"), error
    status, detail = server.call("GET", "/comparisons/by-cli")
    assert status == 200 and detail["state"] == "preparing" and detail["trials"]["waiting"] == 0


@pytest.mark.slow
def test_cancel_is_recorded_in_the_study_and_survives_a_restart(serve, tmp_path):
    server = serve()
    assert server.call("POST", "/comparisons", tiny_comparison())[0] == 201
    status, detail = server.call("POST", "/comparisons/cmp-tiny/cancel")
    assert status == 200 and detail["state"] == "cancelled" and detail["cancelled_at"]
    before = server.call("GET", "/comparisons/cmp-tiny")

    server.kill()  # kill -9: nothing is flushed on the way out
    again = serve(workdir=server.workdir)
    assert again.call("GET", "/comparisons/cmp-tiny") == before
    assert again.call("GET", "/comparisons")[1]["studies"][0]["state"] == "cancelled"
    assert again.call("POST", "/comparisons/missing/cancel")[0] == 404


def test_openapi_docs_and_health(serve):
    server = serve()
    status, health = server.call("GET", "/health")
    assert status == 200 and health == {"status": "ok", "storage": "journal", "tracking": "sqlite"}
    status, schema = server.call("GET", "/openapi.json")
    assert status == 200
    assert {"/sweeps", "/comparisons", "/comparisons/{name}", "/sweeps/{name}/trials", "/sweeps/{name}/cancel",
            "/health"} <= set(schema["paths"])
    import urllib.request

    with urllib.request.urlopen(server.base + "/docs", timeout=10) as page:
        assert page.status == 200 and b"swagger" in page.read().lower()


# The API process itself: serving every route must leave torch (and Lightning) unloaded. An in-process server
# thread, so that this interpreter's sys.modules is the server's.
IN_PROCESS = r"""
import json, sys, threading, time, urllib.request
from pathlib import Path
import uvicorn
from service.api import Settings, create_app
from sweeps.runner import Stores
from sweeps.study import default_storage
from configs.workdir import default_tracking_uri
from tests.service.conftest import call, free_port, tiny_comparison, tiny_sweep

work = Path(sys.argv[1])
app = create_app(Settings(Stores(work, default_storage(work), default_tracking_uri(work)), monitor_seconds=0))
port = free_port()
server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
threading.Thread(target=server.run, daemon=True).start()
while not server.started:
    time.sleep(0.05)
base = f"http://127.0.0.1:{port}"
statuses = [call(base, "POST", "/comparisons", tiny_comparison())[0], call(base, "POST", "/sweeps", tiny_sweep())[0]]
for path in ("/health", "/sweeps", "/comparisons", "/sweeps/sweep-tiny", "/comparisons/cmp-tiny",
             "/comparisons/cmp-tiny/trials", "/sweeps/sweep-tiny/trials"):
    statuses.append(call(base, "GET", path)[0])
statuses.append(call(base, "POST", "/sweeps/sweep-tiny/cancel")[0])
server.should_exit = True
print(json.dumps({"statuses": statuses,
                  "heavy": sorted(m for m in ("torch", "lightning", "pytorch_lightning") if m in sys.modules)}))
"""


@pytest.mark.slow
def test_serving_every_route_imports_no_torch(tmp_path):
    proc = subprocess.run([sys.executable, "-c", IN_PROCESS, str(tmp_path / "work")], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.splitlines()[-1])
    assert out["statuses"] == [201, 201] + [200] * 8, out
    assert out["heavy"] == []
