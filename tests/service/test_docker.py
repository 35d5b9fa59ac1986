"""docker/ without a Docker engine: every nashlab command in compose.yaml is one the CLI accepts, the images'
pins are requirements.lock's, ports stay on loopback and credentials come from the uncommitted env file."""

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


def test_published_ports_are_on_loopback_and_credentials_come_from_the_env_file():
    for name, service in COMPOSE["services"].items():
        for port in service.get("ports", []):
            assert port.startswith("127.0.0.1:"), (name, port)
    text = (DOCKER / "compose.yaml").read_text()
    assert "change-me" not in text and set(VARIABLE.findall(text)) <= set(EXAMPLE)
    ignored = subprocess.run(["git", "check-ignore", "docker/.env"], cwd=ROOT, capture_output=True, text=True)
    assert ignored.returncode == 0, "docker/.env must be ignored by git"


def test_the_images_pin_what_requirements_lock_pins():
    service = pins(DOCKER / "requirements-service.txt")
    assert {k: v for k, v in service.items() if LOCK.get(k) != v} == {}
    assert "torch" not in service and "pytorch-lightning" not in service
    # what the service image leaves out is torch and the packages only torch and Lightning need
    assert set(LOCK) - set(service) == {"torch", "pytorch-lightning", "lightning-utilities", "torchmetrics", "sympy",
                                        "mpmath", "networkx", "setuptools"}
    trainer = (DOCKER / "trainer.Dockerfile").read_text()
    assert "pip install -r requirements.lock" in trainer
    assert re.search(r"torch==([\w.+]+)", trainer).group(1) == LOCK["torch"]


def test_pyproject_requires_fastapi_and_uvicorn_in_ranges_that_admit_the_locks_versions():
    import tomllib

    from packaging.requirements import Requirement

    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    direct = {r.name.lower(): r.specifier for r in map(Requirement, deps)}
    assert {"fastapi", "uvicorn"} <= set(direct)
    assert all(direct[k].contains(LOCK[k]) for k in ("fastapi", "uvicorn"))
