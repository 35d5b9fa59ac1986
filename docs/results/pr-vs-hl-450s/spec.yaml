# PR (intersection/pr-450s, no ground truth) against HL (intersection/hl-450s) with the default comparison's
# 450 s presets: its two methods only, with the same budget (450 s a cell, HL pays the recorded solver seconds
# of its trajectories), ground-truth rule, training pool and test sets as sweeps/specs/compare-default.yaml, so
# its cells are the default comparison's HL and PR cells. Its models are the ones whose Nash gaps the study's
# page compares on the same starts. Three seeds, 6 cells: about 25 minutes with two workers.
kind: comparison
name: pr-vs-hl-450s
description: PR (pr-450s) against HL (hl-450s) on Case 1 (a,a), equal wall-clock budget with ground truth charged
game: intersection
methods:
  - {label: HL, preset: intersection/hl-450s}
  - {label: PR, preset: intersection/pr-450s}
types: ["a,a"]
seeds: [0, 1, 2]
budget: {seconds: 450}
ground_truth: {max_share: 0.5, min_trajectories: 50}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
  - {label: xp, n: 500, domain: xp, seed: 2000, dt: 0.02}
