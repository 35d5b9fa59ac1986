#!/usr/bin/env bash
# The test command: every test, on both cores (pytest-xdist); exit 5 (no tests collected) treated as failure.
#   bash scripts/test.sh            the whole suite (what CI runs)
#   bash scripts/test.sh --fast     the fast tier while working: the tests not marked `slow`
#   bash scripts/test.sh ARGS...    any pytest arguments, e.g. tests/games -k pmp, or -n 0 for one process
# The number of processes is $NASHLAB_TEST_WORKERS (default 2, the cores of the project's machines).
set -uo pipefail
cd "$(dirname "$0")/.."
. .venv/bin/activate
export MLFLOW_DISABLE_TELEMETRY=true MLFLOW_HTTP_REQUEST_MAX_RETRIES=0 MLFLOW_HTTP_REQUEST_TIMEOUT=5
args=()
for arg in "$@"; do
  if [ "$arg" = "--fast" ]; then args+=(-m "not slow"); else args+=("$arg"); fi
done
python -m pytest -q -n "${NASHLAB_TEST_WORKERS:-2}" --dist worksteal "${args[@]}"
rc=$?
if [ "$rc" -eq 5 ]; then echo "pytest collected no tests: failing" >&2; exit 1; fi
exit "$rc"
