# Case 2's VH with 960 steps a gamma level: narrow_road/vh-fast rescaled to 48 000 steps (50 levels of 960), as
# intersection/vh-fast is on Case 1, seed 0, with Table IV's data and test set (the first 600 collision-free
# of 700 X_GT starts). docs/results/vh-narrow-road/README.md has the result.
kind: comparison
name: vh-narrow-road-48k
description: Case 2, VH on narrow_road/vh-fast scaled to 48 000 steps (960 a gamma level), seed 0
game: narrow_road
methods:
  - {label: VH-48k, preset: narrow_road/vh-fast}
seeds: [0]
budget: {steps: 48000}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 700, domain: gt, seed: 1000, dt: 0.02, collision_free: true, limit: 600}
