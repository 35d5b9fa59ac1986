#!/usr/bin/env bash
# The test command: every test, exit 5 (no tests collected) treated as failure.
set -uo pipefail
cd "$(dirname "$0")/.."
. .venv/bin/activate
export MLFLOW_DISABLE_TELEMETRY=true MLFLOW_HTTP_REQUEST_MAX_RETRIES=0 MLFLOW_HTTP_REQUEST_TIMEOUT=5
python -m pytest -q "$@"
rc=$?
if [ "$rc" -eq 5 ]; then echo "pytest collected no tests: failing" >&2; exit 1; fi
exit "$rc"
