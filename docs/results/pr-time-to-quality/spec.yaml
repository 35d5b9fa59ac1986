# intersection/pr-450s (the best of `nashlab sweep pr-time-to-quality`) against intersection/pr-pno-fast (its
# first trial) on the default comparison's test sets: the same budget (450 s a cell; PR pays no ground truth),
# ground-truth rule and test sets as sweeps/specs/compare-default.yaml, so its cells are what the default
# comparison's PR cell would be with either preset. Three seeds, 6 cells: about 25 minutes with two workers.
kind: comparison
name: pr-450s-vs-pr-pno-fast
description: PR tuned for 450 s (pr-450s) against PR with the PNO ingredients (pr-pno-fast), Case 1 (a,a), 450 s a cell
game: intersection
methods:
  - {label: PR-pno-fast, preset: intersection/pr-pno-fast}
  - {label: PR-450s, preset: intersection/pr-450s}
types: ["a,a"]
seeds: [0, 1, 2]
budget: {seconds: 450}
ground_truth: {max_share: 0.5, min_trajectories: 50}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
  - {label: xp, n: 500, domain: xp, seed: 2000, dt: 0.02}
