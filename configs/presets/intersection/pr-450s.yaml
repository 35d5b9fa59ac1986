# Pontryagin rollouts with the PNO ingredients, Case 1 (a,a), for the default comparison's budget: 450 s of
# wall-clock a run (PR trains on no ground truth, so the whole budget trains; `nashlab compare compare-default`).
# The best of `nashlab sweep pr-time-to-quality` (a 2 x 2 factorial, each configuration on three seeds, scored
# on its worst; docs/results/pr-time-to-quality): intersection/pr-pno-fast with the HJI residual on 256
# collocation points a step instead of 1 024 and 32 rollout starts re-drawn every target refresh instead of 64.
# Both halve a step's two costs: about 1.3-2x as many steps in the budget, and the worst seed safer. The budget
# rescales the 12 000 steps below to what it buys, keeping pre-training and the time window in proportion.
extends: intersection/pr-pno-fast
description: PR with the PNO ingredients, intersection (a,a), tuned for the default comparison's 450 s budget
method:
  rollout_starts: 32
data:
  collocation_points: 256
