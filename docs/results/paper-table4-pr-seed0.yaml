# The spec behind Table IV's PR part of docs/results/paper-table4.md: paper-table4's Pontryagin-rollout cell
# (narrow_road/pr-fast, no ground truth in training), seed 0, the same test set as the other methods.
kind: comparison
name: paper-table4-pr-seed0
description: paper-table4, PR only, seed 0
game: narrow_road
methods:
  - {label: PR, preset: narrow_road/pr-fast}
seeds: [0]
budget: {preset: true}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 700, domain: gt, seed: 1000, dt: 0.02, collision_free: true, limit: 600}
