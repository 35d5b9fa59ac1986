# The spec behind the VH-at-48 000-steps part of docs/results/paper-table4.md: Case 2's VH with 960 steps a
# gamma level (narrow_road/vh-fast rescaled to 48 000 steps, as intersection/vh-fast is on Case 1, where 240
# steps a level stayed collision-unaware and 960 worked), seed 0, the same data and test set as Table IV.
kind: comparison
name: paper-table4-vh-48k
description: Case 2, VH on narrow_road/vh-fast scaled to 48 000 steps (960 a gamma level), seed 0
game: narrow_road
methods:
  - {label: VH-48k, preset: narrow_road/vh-fast}
seeds: [0]
budget: {steps: 48000}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 700, domain: gt, seed: 1000, dt: 0.02, collision_free: true, limit: 600}
