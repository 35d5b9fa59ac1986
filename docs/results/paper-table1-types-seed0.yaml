# The spec behind docs/results/paper-table1-types.md: paper-table1 on (a,na), (na,a) and (na,na), seed 0,
# methods longest first so that two workers pack well (one session's share of Table I).
kind: comparison
name: paper-table1-types-seed0
description: paper-table1 on the three type configurations other than (a,a), seed 0 (one session's share)
game: intersection
methods:
  - label: VH
    preset: intersection/vh-fast
    presets_by_types: {"a,na": intersection/vh-fast-a-na, "na,a": intersection/vh-fast-na-a,
                       "na,na": intersection/vh-fast-na-na}
  - label: HL
    preset: intersection/hl-fast
    presets_by_types: {"a,na": intersection/hl-fast-a-na, "na,a": intersection/hl-fast-na-a,
                       "na,na": intersection/hl-fast-na-na}
  - label: SL
    preset: intersection/sl-fast
    presets_by_types: {"a,na": intersection/sl-fast-a-na, "na,a": intersection/sl-fast-na-a,
                       "na,na": intersection/sl-fast-na-na}
  - label: SSL
    preset: intersection/ssl-fast
    presets_by_types: {"a,na": intersection/ssl-fast-a-na, "na,a": intersection/ssl-fast-na-a,
                       "na,na": intersection/ssl-fast-na-na}
types: ["a,na", "na,a", "na,na"]
seeds: [0]
budget: {preset: true}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
  - {label: xp, n: 500, domain: xp, seed: 2000, dt: 0.02}
