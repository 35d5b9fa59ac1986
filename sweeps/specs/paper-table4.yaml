# Table IV of the paper: Case 2 (the narrow road), SL, SSL, HL and VH, each on its full `fast` schedule
# (budget: preset, the paper's protocol), with Pontryagin rollouts (PR, narrow_road/pr-pno-fast: with the
# Pontryagin Neural Operator's ingredients; narrow_road/pr-fast until 2026-12-24) beside them, three seeds, evaluated
# as the paper did on 600 X_GT starts whose ground truth is collision-free (the first 600 such of 700; Case 2
# has no expanded domain). 15 cells; rerunning resumes.
kind: comparison
name: paper-table4
description: Table IV, Case 2, each method on its full fast schedule, PR beside
game: narrow_road
methods:
  - {label: SL, preset: narrow_road/sl-fast}
  - {label: SSL, preset: narrow_road/ssl-fast}
  - {label: HL, preset: narrow_road/hl-fast}
  - {label: VH, preset: narrow_road/vh-fast}
  - {label: PR, preset: narrow_road/pr-pno-fast}
seeds: [0, 1, 2]
budget: {preset: true}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 700, domain: gt, seed: 1000, dt: 0.02, collision_free: true, limit: 600}
