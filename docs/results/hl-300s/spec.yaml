# HL's tuned preset (intersection/hl-450s) at two thirds of the default comparison's budget: 300 s of wall-clock
# a cell with the recorded solver seconds of its ground truth charged, so its training gets about four minutes.
# The same ground-truth rule, training pool and X_GT test set as sweeps/specs/compare-default.yaml; three seeds.
# A budget below the preset's schedule rescales every step schedule (phases, time window, learning rate) in
# proportion. 3 cells: about 12 minutes with two workers.
kind: comparison
name: hl-300s
description: HL (hl-450s) at 300 s a cell with ground truth charged, Case 1 (a,a), three seeds
game: intersection
methods:
  - {label: HL, preset: intersection/hl-450s}
types: ["a,a"]
seeds: [0, 1, 2]
budget: {seconds: 300}
ground_truth: {max_share: 0.5, min_trajectories: 50}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
