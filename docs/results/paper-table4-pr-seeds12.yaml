# The spec behind Table IV's PR part 5 of docs/results/paper-table4.md: paper-table4's Pontryagin-rollout cell
# (narrow_road/pr-fast, no ground truth in training), seeds 1 and 2, the same test set as the other methods.
kind: comparison
name: paper-table4-pr-seeds12
description: paper-table4, PR only, seeds 1 and 2
game: narrow_road
methods:
  - {label: PR, preset: narrow_road/pr-fast}
seeds: [1, 2]
budget: {preset: true}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 700, domain: gt, seed: 1000, dt: 0.02, collision_free: true, limit: 600}
