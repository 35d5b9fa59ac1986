# vh-time-to-quality's best configuration (intersection/vh-450s) against the preset it was tuned from
# (intersection/vh-fast) on the test sets, at the default comparison's budget: the same budget (450 s a cell;
# VH trains on no ground truth, so the whole of it trains), training pool and test sets as
# sweeps/specs/compare-default.yaml, so its VH cells are the default comparison's. Three seeds, 6 cells:
# about 25 minutes with two workers.
kind: comparison
name: vh-450s-vs-vh-fast
description: VH tuned for 450 s (vh-450s) against vh-fast on Case 1 (a,a), equal wall-clock budget
game: intersection
methods:
  - {label: VH, preset: intersection/vh-fast}
  - {label: VH-450s, preset: intersection/vh-450s}
types: ["a,a"]
seeds: [0, 1, 2]
budget: {seconds: 450}
ground_truth: {max_share: 0.5, min_trajectories: 50}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
  - {label: xp, n: 500, domain: xp, seed: 2000, dt: 0.02}
