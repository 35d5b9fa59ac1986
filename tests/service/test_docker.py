"""docker/ without a Docker engine: every nashlab command in compose.yaml is one the CLI accepts, the images'
pins are requirements.lock's, ports stay on loopback and credentials come from the uncommitted env file, the
images take their base (and the trainer its torch index) as build arguments, the MLflow server and the API have
healthchecks. bench/containers.sh builds and runs them for real (root, minutes: not the test suite)."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest
import yaml

from service.cli import build_parser

ROOT = Path(__file__).resolve().parents[2]
DOCKER = ROOT / "docker"
COMPOSE = yaml.safe_load((DOCKER / "compose.yaml").read_text())
VARIABLE = re.compile(r"\$\{(\w+)\}")


def pins(path: Path) -> dict[str, str]:
    out = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip().removesuffix("\\").strip()
        if line and not line.startswith("--hash="):  # requirements.lock's hashes: tests/test_packaging.py
            name, sep, version = line.partition("==")
            assert sep, f"{path.name}: {line!r} is not pinned with =="
            out[re.sub(r"\[.*\]", "", name).lower().replace("_", "-")] = version
    return out


LOCK = pins(ROOT / "requirements.lock")
EXAMPLE = dict(line.split("=", 1) for line in (DOCKER / "env.example").read_text().splitlines()
               if line and not line.startswith("#"))


def _argv(service: dict) -> list[str]:
    """The service's command with compose's ``${VAR}`` filled from env.example."""
    return [VARIABLE.sub(lambda m: EXAMPLE[m.group(1)], part) for part in service["command"]]


NASHLAB = {name: s for name, s in COMPOSE["services"].items() if "entrypoint" not in s and "command" in s}


def test_compose_runs_the_api_the_monitor_and_workers_from_the_nashlab_images():
    assert set(NASHLAB) == {"api", "monitor", "worker"}
    assert {s["image"].split(":")[0] for s in NASHLAB.values()} == {"nashlab-service", "nashlab-trainer"}
    assert NASHLAB["api"]["image"].startswith("nashlab-service")  # the API image has no torch


@pytest.mark.parametrize("name", sorted(NASHLAB))
def test_every_nashlab_command_in_compose_is_accepted_by_the_cli(name):
    args = build_parser().parse_args(_argv(NASHLAB[name]))  # SystemExit (a failure) on an unknown option
    assert callable(args.func)
    if args.command in ("serve", "worker"):
        assert args.storage.startswith("postgresql+psycopg://") and args.tracking_uri == "http://mlflow:5000"


def test_the_api_in_compose_listens_beyond_loopback_only_with_the_env_files_token(monkeypatch):
    from service.net import loopback
    from service.serve_cmd import TOKEN_ENV, read_token

    args = build_parser().parse_args(_argv(NASHLAB["api"]))
    assert not loopback(args.host) and args.token_file is None
    monkeypatch.setenv(TOKEN_ENV, EXAMPLE[TOKEN_ENV])  # env_file: .env hands it to the container
    assert read_token(None) == EXAMPLE[TOKEN_ENV]


@pytest.mark.slow
def test_the_mlflow_server_serves_artifacts_with_the_job_runner_off():
    mlflow = COMPOSE["services"]["mlflow"]
    assert mlflow["entrypoint"] == ["mlflow"] and mlflow["command"][0] == "server"
    assert "--serve-artifacts" in mlflow["command"]
    assert mlflow["environment"]["MLFLOW_SERVER_ENABLE_JOB_EXECUTION"] == "false"
    subprocess.run(["mlflow", *mlflow["command"][:1], "--help"], check=True, capture_output=True, timeout=120)


@pytest.mark.parametrize("name, port, dependants",
                         [("mlflow", 5000, {"api", "monitor", "worker"}), ("api", 8000, set())])
def test_the_mlflow_server_and_the_api_have_healthchecks_the_others_wait_for(name, port, dependants):
    service = COMPOSE["services"][name]
    test = service["healthcheck"]["test"]
    # the images have no curl: Python's urllib against the port the service's own command listens on
    assert test[:3] == ["CMD", "python", "-c"] and f"http://127.0.0.1:{port}/health" in test[3]
    assert str(port) in service["command"][service["command"].index("--port") + 1]
    compile(test[3], "healthcheck", "exec")
    waiting = [other for other, s in COMPOSE["services"].items() if name in s.get("depends_on", {})]
    assert set(waiting) == dependants  # the workers and the monitor need the MLflow server, nothing the API
    assert all(COMPOSE["services"][o]["depends_on"][name]["condition"] == "service_healthy" for o in waiting)


def test_services_that_can_exit_on_a_slow_start_are_restarted():
    # a worker exits 2 when no MLflow server answers at start; the server and the API exit when PostgreSQL does
    # not answer yet (an engine that starts them in order only, as podman-compose with podman < 4.6 does)
    services = COMPOSE["services"]
    assert {name: services[name].get("restart") for name in ("mlflow", "api", "monitor", "worker")} == \
        {"mlflow": "on-failure", "api": "on-failure", "monitor": "on-failure", "worker": "unless-stopped"}


def test_published_ports_are_on_loopback_and_credentials_come_from_the_env_file():
    for name, service in COMPOSE["services"].items():
        for port in service.get("ports", []):
            assert port.startswith("127.0.0.1:"), (name, port)
    text = (DOCKER / "compose.yaml").read_text()
    assert "change-me" not in text and set(VARIABLE.findall(text)) <= set(EXAMPLE)
    ignored = subprocess.run(["git", "check-ignore", "docker/.env"], cwd=ROOT, capture_output=True, text=True)
    assert ignored.returncode == 0, "docker/.env must be ignored by git"


#: what the service image leaves out of requirements.lock, and why (docker/requirements-service.txt's header)
TORCH_ONLY = {"torch", "pytorch-lightning", "lightning-utilities", "torchmetrics", "sympy", "mpmath", "networkx",
              "setuptools"}
#: never imported by `nashlab serve` (its monitor runs in the trainer image) nor by `mlflow server`: measured by
#: bench/containers.sh, whose stack runs the API and the MLflow server from this image through a whole comparison
NEVER_IMPORTED = {
    "pytest", "pytest-xdist", "execnet", "iniconfig", "pluggy", "ruff",  # test tools
    "dask", "distributed", "partd", "locket", "toolz", "zict", "tblib", "sortedcontainers", "msgpack", "tornado",
    "fsspec",  # ground truth's parallel generation (the monitor's)
    "matplotlib", "contourpy", "cycler", "fonttools", "kiwisolver", "pillow", "pyparsing",  # a finished study's plots
    "scikit-learn", "skops", "joblib", "threadpoolctl", "prettytable", "wcwidth",  # mlflow's sklearn flavour
    "docker", "huey", "gunicorn",  # mlflow projects, its job runner (off), its gunicorn mode (uvicorn serves)
}


def test_the_images_pin_what_requirements_lock_pins():
    service = pins(DOCKER / "requirements-service.txt")
    assert {k: v for k, v in service.items() if LOCK.get(k) != v} == {}
    assert "torch" not in service and "pytorch-lightning" not in service
    # what the service image leaves out is torch, the packages only torch and Lightning need, and what it never
    # imports; installed with --no-deps, so that mlflow's declared matplotlib or scikit-learn are not pulled back
    assert set(LOCK) - set(service) == TORCH_ONLY | NEVER_IMPORTED
    assert "pip install --no-deps -r requirements-service.txt" in (DOCKER / "service.Dockerfile").read_text()
    trainer = (DOCKER / "trainer.Dockerfile").read_text()
    assert "pip install -r requirements.lock" in trainer
    # torch: the lock's own line (pin and hash) from TORCH_INDEX_URL only, never PyPI's CUDA build
    assert "awk '/^torch==/" in trainer and "--no-deps --require-hashes --index-url \"${TORCH_INDEX_URL}\"" in trainer
    assert "ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu" in trainer
    assert LOCK["torch"].endswith("+cpu")  # a local version PyPI does not have


@pytest.mark.parametrize("image", ["trainer", "service"])
def test_the_images_take_their_base_as_a_build_argument_and_copy_every_package_they_import(image):
    import tomllib

    text = (DOCKER / f"{image}.Dockerfile").read_text()
    assert re.search(r"^ARG BASE_IMAGE=python:3\.11-slim\nFROM \$\{BASE_IMAGE\}$", text, re.M)
    copied = set(re.findall(r"^COPY (\w+) \1$", text, re.M))
    packages = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]["find"]["include"]
    packages = {p.rstrip("*") for p in packages}
    if image == "trainer":
        assert copied == packages  # training/ included: the worker imports it
    else:
        assert copied == {"games", "configs", "sweeps", "service"}  # what the API imports; the image has no torch


def test_pyproject_requires_fastapi_and_uvicorn_in_ranges_that_admit_the_locks_versions():
    import tomllib

    from packaging.requirements import Requirement

    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    direct = {r.name.lower(): r.specifier for r in map(Requirement, deps)}
    assert {"fastapi", "uvicorn"} <= set(direct)
    assert all(direct[k].contains(LOCK[k]) for k in ("fastapi", "uvicorn"))
