# The spec behind docs/results/paper-table4.md: paper-table4 with seed 0 only and without PR (one session's share).
name: paper-table4-seed0
description: paper-table4 with seed 0 only and without PR (one session's share of
  Table IV)
kind: comparison
game: narrow_road
methods:
- label: SL
  preset: narrow_road/sl-fast
  overrides: {}
- label: SSL
  preset: narrow_road/ssl-fast
  overrides: {}
- label: HL
  preset: narrow_road/hl-fast
  overrides: {}
- label: VH
  preset: narrow_road/vh-fast
  overrides: {}
types: []
seeds:
- 0
budget:
  steps: null
  seconds: null
  points: null
  preset: true
ground_truth:
  max_share: 0.5
  min_trajectories: 20
data:
  n: 1000
  domain: gt
  seed: 0
  dt: 0.1
  collision_free: false
  limit: null
validation: null
tests:
- n: 700
  domain: gt
  seed: 1000
  dt: 0.02
  collision_free: true
  limit: 600
  label: gt
