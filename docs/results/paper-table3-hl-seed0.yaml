# The spec behind HL's Table III row in docs/results/paper-table3.md: HL on all four type pairs, seed 0, each
# on its full intersection/hl-fast-<types> schedule (the models Table III's belief experiment acts with).
# The same cells as paper-table1's HL, so its Table I cells double as a check against earlier runs.
kind: comparison
name: paper-table3-hl-seed0
description: HL on the four type pairs, seed 0 (Table III's HL models)
game: intersection
methods:
  - label: HL
    preset: intersection/hl-fast
    presets_by_types: {"a,na": intersection/hl-fast-a-na, "na,a": intersection/hl-fast-na-a,
                       "na,na": intersection/hl-fast-na-na}
types: ["a,a", "a,na", "na,a", "na,na"]
seeds: [0]
budget: {preset: true}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
  - {label: xp, n: 500, domain: xp, seed: 2000, dt: 0.02}
