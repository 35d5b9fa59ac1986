# The spec behind the second part of docs/results/paper-table1-types.md: the cells of
# paper-table1-types-seed0 that the first part deferred and that one session could afford, each method
# restricted to its missing type pairs (methods.*.types), longest first so that two workers pack well.
# Written with presets_by_types naming the per-configuration presets intersection/<method>-fast-<types>;
# those are gone (issue 28): the spec's types give the same configs, name and description aside
# (tests/configs/test_presets.py).
kind: comparison
name: paper-table1-types-seed0-rest
description: paper-table1, seed 0, the deferred cells of VH (na,na) and SL on (a,na), (na,a), (na,na)
game: intersection
methods:
  - label: VH
    preset: intersection/vh-fast
    types: ["na,na"]
  - label: SL
    preset: intersection/sl-fast
types: ["a,na", "na,a", "na,na"]
seeds: [0]
budget: {preset: true}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
  - {label: xp, n: 500, domain: xp, seed: 2000, dt: 0.02}
