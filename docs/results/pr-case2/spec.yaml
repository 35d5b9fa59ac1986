# PR (narrow_road/pr-pno-fast, no ground truth) against HL (narrow_road/hl-fast) on Case 2 (the narrow road):
# paper-table4's HL and PR cells alone, each on its full fast schedule (budget: preset), three seeds, the same
# training pool and test set as sweeps/specs/paper-table4.yaml (600 collision-free X_GT starts of 700).
# 6 cells: about 20 minutes with two workers.
kind: comparison
name: pr-case2
description: PR (pr-pno-fast) against HL (hl-fast) on Case 2, full fast schedules
game: narrow_road
methods:
  - {label: HL, preset: narrow_road/hl-fast}
  - {label: PR, preset: narrow_road/pr-pno-fast}
seeds: [0, 1, 2]
budget: {preset: true}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 700, domain: gt, seed: 1000, dt: 0.02, collision_free: true, limit: 600}
