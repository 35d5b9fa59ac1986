# The spec behind the seeds 1 and 2 part of docs/results/paper-table4.md: paper-table4's SL, SSL, HL and VH
# on seeds 1 and 2 (seed 0 is paper-table4-seed0), the same data and test set; PR left out, as for seed 0.
kind: comparison
name: paper-table4-seeds12
description: paper-table4, seeds 1 and 2, SL, SSL, HL and VH
game: narrow_road
methods:
  - {label: SL, preset: narrow_road/sl-fast}
  - {label: SSL, preset: narrow_road/ssl-fast}
  - {label: HL, preset: narrow_road/hl-fast}
  - {label: VH, preset: narrow_road/vh-fast}
seeds: [1, 2]
budget: {preset: true}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 700, domain: gt, seed: 1000, dt: 0.02, collision_free: true, limit: 600}
