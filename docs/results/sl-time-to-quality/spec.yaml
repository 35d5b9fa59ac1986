# sl-time-to-quality's best configuration (intersection/sl-450s) against the preset it was tuned from
# (intersection/sl-fast) on the test sets, at the default comparison's budget: the same budget (450 s a cell,
# the ground truth SL trains on charged), training pool and test sets as sweeps/specs/compare-default.yaml,
# so its SL cells are the default comparison's. Three seeds, 6 cells: about 25 minutes with two workers.
kind: comparison
name: sl-450s-vs-sl-fast
description: SL tuned for 450 s (sl-450s) against sl-fast on Case 1 (a,a), equal wall-clock budget with ground truth charged
game: intersection
methods:
  - {label: SL, preset: intersection/sl-fast}
  - {label: SL-450s, preset: intersection/sl-450s}
types: ["a,a"]
seeds: [0, 1, 2]
budget: {seconds: 450}
ground_truth: {max_share: 0.5, min_trajectories: 50}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
  - {label: xp, n: 500, domain: xp, seed: 2000, dt: 0.02}
