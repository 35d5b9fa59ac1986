# The spec behind HL (na,a) in docs/results/paper-table1-types.md: paper-table1's HL, seed 0, on (na,a), the
# pair whose cell the first part stopped part-way (run in the same work directory as
# paper-table1-types-seed0-rest, whose data sets it shares).
kind: comparison
name: paper-table1-types-seed0-hl
description: paper-table1, seed 0, HL on (na,a)
game: intersection
methods:
  - label: HL
    preset: intersection/hl-fast
    presets_by_types: {"na,a": intersection/hl-fast-na-a}
types: ["na,a"]
seeds: [0]
budget: {preset: true}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
  - {label: xp, n: 500, domain: xp, seed: 2000, dt: 0.02}
