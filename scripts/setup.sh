#!/usr/bin/env bash
# One command for a fresh machine: a virtual environment with every pinned dependency and nashlab itself.
set -euo pipefail
cd "$(dirname "$0")/.."
python3.11 -m venv .venv 2>/dev/null || python3 -m venv .venv
. .venv/bin/activate
python -m pip install -q -r requirements.lock
python -m pip install -q --no-deps -e '.[dev]'
