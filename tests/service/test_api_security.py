"""Bad and hostile input to the HTTP API: a 4xx with a message naming the field, and nothing created.

Real ``nashlab serve`` processes on loopback; after every refusal the storage itself is read to check that
no study appeared. Also: the bearer token, the loopback-only default, and database passwords kept out of
answers and logs (a fresh PostgreSQL database, reached with a password that trust auth ignores).
"""

from __future__ import annotations

import http.client
import json
import subprocess
import sys

import pytest
import yaml

from tests.conftest import fresh_postgres_database
from tests.service.conftest import ROOT, study_names, tiny_comparison, tiny_sweep

TOKEN = "t0k3n-for-the-tests-" + "x" * 16


def _refused(server, path, body, status, starts, **kwargs):
    got, answer = server.call("POST", path, body, **kwargs)
    assert got == status, answer
    assert set(answer) == {"detail"} and answer["detail"].startswith(starts), answer
    assert "Traceback" not in answer["detail"]
    assert study_names(server.workdir) == []
    return answer["detail"]


def test_bad_specs_are_refused_naming_the_field_and_create_nothing(serve, tmp_path):
    server = serve()
    _refused(server, "/comparisons", tiny_comparison(colour="red"), 422, "colour: unknown key")
    _refused(server, "/comparisons", tiny_comparison(seeds=["zero"]), 422, "seeds.0:")
    _refused(server, "/comparisons", tiny_comparison(budget={"steps": "many"}), 422, "budget.steps:")
    _refused(server, "/sweeps", tiny_sweep(trials=1.5), 422, "trials:")
    _refused(server, "/comparisons", tiny_comparison(budget={"steps": 3}), 422,
             "budget: 3 is too few steps for intersection/vh-fast")
    _refused(server, "/sweeps", "name: [unclosed", 422, "spec: not valid YAML", content_type="text/yaml")
    _refused(server, "/sweeps", "{not json", 422, "body: not valid JSON")
    _refused(server, "/sweeps", "name: x", 415, "content-type: 'text/plain'", content_type="text/plain")
    _refused(server, "/sweeps", [1, 2], 422, "spec: must be a mapping")


def test_a_yaml_python_tag_is_refused_and_never_constructed(serve, tmp_path):
    server = serve()
    marker = tmp_path / "pwned"
    text = yaml.safe_dump(tiny_comparison()) + f"description: !!python/object/apply:os.system ['touch {marker}']\n"
    _refused(server, "/comparisons", text, 422, "spec: not valid YAML", content_type="application/yaml")
    assert not marker.exists()


def test_file_paths_and_files_as_presets_are_refused(serve, tmp_path):
    server = serve()
    outside = tmp_path / "elsewhere.yaml"  # a valid preset file outside the work directory
    outside.write_text((ROOT / "configs" / "presets" / "intersection" / "ssl-fast.yaml").read_text())
    _refused(server, "/comparisons", tiny_comparison(data={"n": 6, "path": "/etc/passwd"}), 422,
             "data.path: unknown key")
    moved = [{"label": "SSL", "preset": str(outside)}]
    _refused(server, "/comparisons", tiny_comparison(methods=moved), 422, "methods[0].preset:")
    sneaky = [{"label": "SSL", "preset": "intersection/ssl-fast", "overrides": {"data.dataset": "/etc"}}]
    _refused(server, "/comparisons", tiny_comparison(methods=sneaky), 422, "methods[0].overrides.data.dataset:")
    _refused(server, "/sweeps", tiny_sweep(overrides={"data.validation_dataset": "../x"}), 422,
             "overrides.data.validation_dataset:")
    _refused(server, "/sweeps", tiny_sweep(base=str(outside)), 422, "base:")


def test_trial_counts_and_dataset_sizes_are_capped(serve):
    server = serve("--max-trials", "50")
    _refused(server, "/sweeps", tiny_sweep(trials=51), 422, "trials: 51 trials exceed this API's limit of 50")
    _refused(server, "/comparisons", tiny_comparison(seeds=list(range(26))), 422, "seeds: 52 cells")
    _refused(server, "/comparisons", tiny_comparison(data={"n": 10**6}), 422, "data.n:")


def test_an_oversized_body_is_refused_announced_or_chunked(serve):
    server = serve()
    big = json.dumps({**tiny_comparison(), "description": "x" * 300_000})
    _refused(server, "/comparisons", big, 413, "body: 300")
    # no Content-Length: the API counts what it reads and stops past the limit
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=30)
    conn.putrequest("POST", "/comparisons")
    conn.putheader("Content-Type", "application/json")
    conn.putheader("Transfer-Encoding", "chunked")
    conn.endheaders()
    for start in range(0, len(big), 65536):
        piece = big[start:start + 65536].encode()
        conn.send(f"{len(piece):x}\r\n".encode() + piece + b"\r\n")
    conn.send(b"0\r\n\r\n")
    answer = conn.getresponse()
    assert answer.status == 413 and json.loads(answer.read())["detail"].startswith("body: more than 262144 bytes")
    assert study_names(server.workdir) == []


def test_an_unreachable_tracking_store_is_503_and_creates_no_study(serve):
    server = serve("--tracking-uri", "http://127.0.0.1:1")
    _refused(server, "/comparisons", tiny_comparison(), 503, "tracking: the MLflow tracking store does not answer")


@pytest.mark.slow
def test_a_token_is_required_when_configured_and_compared_exactly(serve, tmp_path):
    token_file = tmp_path / "token"
    token_file.write_text(TOKEN + "\n")
    server = serve("--token-file", str(token_file))
    assert server.call("GET", "/health")[0] == 200  # health and docs stay open: they show no data
    assert _refused(server, "/comparisons", tiny_comparison(), 401, "authorization: missing")
    _refused(server, "/comparisons", tiny_comparison(), 401, "authorization: wrong token", token=TOKEN[:-1])
    _refused(server, "/comparisons", tiny_comparison(), 401, "authorization: wrong token", token=TOKEN + "x")
    assert server.call("GET", "/comparisons")[0] == 401
    status, _ = server.call("POST", "/comparisons", tiny_comparison(), token=TOKEN)
    assert status == 201 and study_names(server.workdir) == ["cmp-tiny"]
    assert server.call("GET", "/comparisons/cmp-tiny", token=TOKEN)[0] == 200


def _serve_fails(tmp_path, *args, env=None):
    import os

    proc = subprocess.run([sys.executable, "-m", "service.cli", "serve", "--workdir", str(tmp_path / "work"), *args],
                          cwd=ROOT, capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})})
    assert proc.returncode == 2, proc.stderr[-2000:]
    return proc.stderr.strip().splitlines()[-1]


@pytest.mark.slow
def test_listening_beyond_loopback_needs_a_token(tmp_path, monkeypatch):
    monkeypatch.delenv("NASHLAB_API_TOKEN", raising=False)
    assert _serve_fails(tmp_path, "--host", "0.0.0.0").startswith("nashlab serve: error: --host: 0.0.0.0 is reachable")
    assert _serve_fails(tmp_path, "--host", "0.0.0.0", env={"NASHLAB_API_TOKEN": "short"}).startswith(
        "nashlab serve: error: $NASHLAB_API_TOKEN: the token must be at least 16 characters")
    assert _serve_fails(tmp_path, "--token-file", str(tmp_path / "none")).startswith(
        "nashlab serve: error: --token-file: cannot read")
    assert _serve_fails(tmp_path, "--monitor-only", "--monitor-seconds", "0").startswith(
        "nashlab serve: error: --monitor-seconds: --monitor-only needs a positive interval")
    assert _serve_fails(tmp_path, "--status-max-age", "-1").startswith(
        "nashlab serve: error: --status-max-age: -1.0; give 0 or more seconds")


@pytest.fixture
def pg_url():
    """A fresh PostgreSQL database on this machine's server, as a URL carrying a password (trust auth ignores
    it, so it can be checked for leaks)."""
    with fresh_postgres_database("nashlab_api") as name:
        yield f"postgresql+psycopg://postgres:hunter2secret@127.0.0.1:5432/{name}"


@pytest.mark.slow
def test_database_passwords_are_never_returned_or_logged(serve, tmp_path, pg_url):
    server = serve("--storage", pg_url)
    status, health = server.call("GET", "/health")
    assert status == 200 and health["storage"] == "postgresql"
    answers = [server.call("POST", "/comparisons", tiny_comparison()), server.call("GET", "/comparisons"),
               server.call("GET", "/comparisons/cmp-tiny"), server.call("POST", "/sweeps", {"name": "x"})]
    assert answers[0][0] == 201 and answers[3][0] == 422
    server.stop()
    assert "hunter2secret" not in json.dumps(answers)
    log = server.output()
    assert "postgres:***@127.0.0.1" in log and "hunter2secret" not in log

    # an unreachable database: refused before listening, the password masked in the message
    unreachable = pg_url.replace(":5432/", ":1/")
    message = _serve_fails(tmp_path, "--storage", unreachable)
    assert message.startswith("nashlab serve: error: --storage: cannot reach postgresql+psycopg://postgres:***@")
    assert "hunter2secret" not in message
