# The spec behind docs/results/paper-table1-types.md: paper-table1 on (a,na), (na,a) and (na,na), seed 0,
# methods longest first so that two workers pack well (one session's share of Table I).
# Written with presets_by_types naming the per-configuration presets intersection/<method>-fast-<types>;
# those are gone (issue 28): the spec's types give the same configs, name and description aside
# (tests/configs/test_presets.py).
kind: comparison
name: paper-table1-types-seed0
description: paper-table1 on the three type configurations other than (a,a), seed 0 (one session's share)
game: intersection
methods:
  - label: VH
    preset: intersection/vh-fast
  - label: HL
    preset: intersection/hl-fast
  - label: SL
    preset: intersection/sl-fast
  - label: SSL
    preset: intersection/ssl-fast
types: ["a,na", "na,a", "na,na"]
seeds: [0]
budget: {preset: true}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
  - {label: xp, n: 500, domain: xp, seed: 2000, dt: 0.02}
