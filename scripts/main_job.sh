#!/usr/bin/env bash
# The main job on the embedded default (no servers; everything under $NASHLAB_WORKDIR, default ./nashlab-work):
# the default equal-budget comparison, SL vs SSL vs HL vs VH vs PR on Case 1 (a,a), three seeds, 450 s of wall-clock
# per cell with the ground truth a method trains on charged to it; it ends by printing Table I (Wilson
# intervals, seeds pooled) and the `mlflow ui` command that browses it. Rerunning resumes where it stopped.
# About an hour on an idle 2-core machine.
#   SPEC=compare-default (a shipped spec or a YAML file)  WORKERS=2  THREADS=1  BUDGET= (e.g. 600s: replaces the
#   spec's budget, which makes it another study)
set -euo pipefail
cd "$(dirname "$0")/.."
. .venv/bin/activate
export NASHLAB_WORKDIR=${NASHLAB_WORKDIR:-$PWD/nashlab-work}
nashlab compare "${SPEC:-compare-default}" --workers "${WORKERS:-2}" --threads "${THREADS:-1}" \
  ${BUDGET:+--budget "$BUDGET"}
