# hl-time-to-quality's best configuration (intersection/hl-450s) against the preset it was tuned from
# (intersection/hl-fast) on the test sets, at the default comparison's budget: the same budget (450 s a cell,
# HL pays the recorded solver seconds of its trajectories), ground-truth rule, training pool and test sets as
# sweeps/specs/compare-default.yaml, so its HL cells are the default comparison's. Three seeds, 6 cells:
# about 25 minutes with two workers.
kind: comparison
name: hl-450s-vs-hl-fast
description: HL tuned for 450 s (hl-450s) against hl-fast on Case 1 (a,a), equal wall-clock budget with ground truth charged
game: intersection
methods:
  - {label: HL, preset: intersection/hl-fast}
  - {label: HL-450s, preset: intersection/hl-450s}
types: ["a,a"]
seeds: [0, 1, 2]
budget: {seconds: 450}
ground_truth: {max_share: 0.5, min_trajectories: 50}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
  - {label: xp, n: 500, domain: xp, seed: 2000, dt: 0.02}
