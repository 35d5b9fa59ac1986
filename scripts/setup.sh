#!/usr/bin/env bash
# One command for a fresh machine: a virtual environment with exactly requirements.lock (every version pinned, every
# file checked against its sha256) and nashlab itself, editable, without dependencies (the lock has them all).
set -euo pipefail
cd "$(dirname "$0")/.."
python3.11 -m venv .venv 2>/dev/null || python3 -m venv .venv
. .venv/bin/activate
python -m pip install -q --require-hashes -r requirements.lock
# setuptools (the build backend) is in the lock: no isolated build environment to fetch
python -m pip install -q --no-deps --no-build-isolation -e .
