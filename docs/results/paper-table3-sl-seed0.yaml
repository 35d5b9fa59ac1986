# The spec behind SL's Table III row in docs/results/paper-table3.md: SL on all four type pairs, seed 0, each
# on its full intersection/sl-fast-<types> schedule (the models Table III's belief experiment acts with).
# The same cells as paper-table1's SL, so its Table I cells double as a check against earlier runs.
kind: comparison
name: paper-table3-sl-seed0
description: SL on the four type pairs, seed 0 (Table III's SL models)
game: intersection
methods:
  - label: SL
    preset: intersection/sl-fast
    presets_by_types: {"a,na": intersection/sl-fast-a-na, "na,a": intersection/sl-fast-na-a,
                       "na,na": intersection/sl-fast-na-na}
types: ["a,a", "a,na", "na,a", "na,na"]
seeds: [0]
budget: {preset: true}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
  - {label: xp, n: 500, domain: xp, seed: 2000, dt: 0.02}
