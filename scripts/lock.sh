#!/usr/bin/env bash
# Regenerates requirements.lock from pyproject.toml's ranges (with the dev and ui extras): exact versions and sha256 hashes
# of every package, for Python 3.11 on Linux, resolved by uv against PyPI plus the torch CPU wheel (find-links).
# The versions already in the lock are kept; to move one: bash scripts/lock.sh --upgrade-package NAME (or --upgrade).
# uv is not a dependency of nashlab: put it anywhere but .venv (pip install uv) or point UV at it.
set -euo pipefail
cd "$(dirname "$0")/.."
UV=${UV:-uv}
command -v "$UV" >/dev/null || { echo "scripts/lock.sh: '$UV' not found (pip install uv, or UV=/path/to/uv)" >&2; exit 1; }
"$UV" pip compile pyproject.toml --extra dev --extra ui --python-version 3.11 --generate-hashes \
  --find-links "${TORCH_WHEELS:-/opt/wheels}" -c scripts/lock-constraints.txt \
  --custom-compile-command "bash scripts/lock.sh" --no-progress -q -o requirements.lock "$@"
