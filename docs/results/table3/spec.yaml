# The models Table III acts with: HL and SL on all four type configurations, seed 0, each on its full
# intersection/{hl,sl}-fast schedule at its types (budget: preset). They are paper-table1's HL and SL cells of
# seed 0, so the study's own Table I doubles as a check against docs/results/table1/. Rerunning resumes.
# The exported models are kept in docs/results/table3/models/ (docs/results/table3/README.md).
kind: comparison
name: table3-models-seed0
description: HL and SL on the four type pairs, seed 0 (the models of Table III)
game: intersection
methods:
  - {label: HL, preset: intersection/hl-fast}
  - {label: SL, preset: intersection/sl-fast}
types: ["a,a", "a,na", "na,a", "na,na"]
seeds: [0]
budget: {preset: true}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
  - {label: xp, n: 500, domain: xp, seed: 2000, dt: 0.02}
