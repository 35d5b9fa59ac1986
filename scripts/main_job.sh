#!/usr/bin/env bash
# The main job on the embedded default (no servers; everything under $NASHLAB_WORKDIR, default ./nashlab-work):
# Case 1 (a,a) ground truth (1000 training and 600 test trajectories), HL training on a wall-clock budget,
# closed-loop evaluation of the trained model. Rerunning resumes the ground truth where it stopped.
# On an idle 2-core machine: ground truth about 2 + 1.5 minutes, training about 15 minutes (2 threads).
#   MAX_TIME=25m  training cap   THREADS=2  torch threads (1 on a shared machine)   N_TRAIN=1000 / N_TEST=600
set -euo pipefail
cd "$(dirname "$0")/.."
. .venv/bin/activate
export NASHLAB_WORKDIR=${NASHLAB_WORKDIR:-$PWD/nashlab-work}
data=$NASHLAB_WORKDIR/data
nashlab generate intersection --types a,a --n "${N_TRAIN:-1000}" --domain gt --seed 0 --jobs 2 --out "$data/case1_aa_train"
nashlab generate intersection --types a,a --n "${N_TEST:-600}" --domain gt --seed 1000 --dt 0.02 --jobs 2 \
  --out "$data/case1_aa_test_gt"
nashlab train intersection/hl-fast --data "$data/case1_aa_train" --set trainer.cpu_threads="${THREADS:-2}" \
  --max-time "${MAX_TIME:-25m}" | tee "$NASHLAB_WORKDIR/train.out"
run=$(sed -n 's/^mlflow_run_id=//p' "$NASHLAB_WORKDIR/train.out" | tail -n 1)
[ -n "$run" ] || { echo "main_job: training reported no MLflow run" >&2; exit 1; }
nashlab evaluate --model "$run" --test "$data/case1_aa_test_gt"
echo "browse: mlflow ui --backend-store-uri sqlite:///$NASHLAB_WORKDIR/mlflow.db"
