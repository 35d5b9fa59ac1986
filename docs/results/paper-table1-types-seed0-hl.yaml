# The spec behind HL (na,a) in docs/results/paper-table1-types.md: paper-table1's HL, seed 0, on (na,a), the
# pair whose cell the first part stopped part-way (run in the same work directory as
# paper-table1-types-seed0-rest, whose data sets it shares).
# Written with presets_by_types naming the per-configuration presets intersection/<method>-fast-<types>;
# those are gone (issue 28): the spec's types give the same configs, name and description aside
# (tests/configs/test_presets.py).
kind: comparison
name: paper-table1-types-seed0-hl
description: paper-table1, seed 0, HL on (na,a)
game: intersection
methods:
  - label: HL
    preset: intersection/hl-fast
types: ["na,a"]
seeds: [0]
budget: {preset: true}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
  - {label: xp, n: 500, domain: xp, seed: 2000, dt: 0.02}
