# One of the two specs behind docs/results/paper-table1-seed0.md: HL and SL on (a,a), seed 0, into the same
# work directory as paper-table1-types-seed0, so that one report has HL and SL models of all four type pairs
# (Table III).
kind: comparison
name: paper-table1-aa-hl-sl-seed0
description: paper-table1's HL and SL on (a,a), seed 0 (with paper-table1-types-seed0, Table III)
game: intersection
methods:
  - {label: HL, preset: intersection/hl-fast}
  - {label: SL, preset: intersection/sl-fast}
types: ["a,a"]
seeds: [0]
budget: {preset: true}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
  - {label: xp, n: 500, domain: xp, seed: 2000, dt: 0.02}
