# The spec behind HL's Table III row in docs/results/paper-table3.md: HL on all four type pairs, seed 0, each
# on intersection/hl-fast's full schedule at its types (the models Table III's belief experiment acts with).
# The same cells as paper-table1's HL, so its Table I cells double as a check against earlier runs.
# Written with presets_by_types naming the per-configuration presets intersection/<method>-fast-<types>;
# those are gone (issue 28): the spec's types give the same configs, name and description aside
# (tests/configs/test_presets.py).
kind: comparison
name: paper-table3-hl-seed0
description: HL on the four type pairs, seed 0 (Table III's HL models)
game: intersection
methods:
  - label: HL
    preset: intersection/hl-fast
types: ["a,a", "a,na", "na,a", "na,na"]
seeds: [0]
budget: {preset: true}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
  - {label: xp, n: 500, domain: xp, seed: 2000, dt: 0.02}
