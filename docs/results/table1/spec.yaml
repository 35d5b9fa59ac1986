# Table I beyond (a,a): paper-table1's cells on the three type configurations (a,na), (na,a) and (na,na),
# seed 0, each method on its full intersection/*-fast schedule at those types (budget: preset, the paper's
# protocol). Methods longest first, so that two workers pack well. Rerunning the command resumes: finished
# cells never rerun. docs/results/table1/README.md has the measured cells.
kind: comparison
name: table1-types-seed0
description: Table I on (a,na), (na,a) and (na,na), seed 0, each method on its full fast schedule
game: intersection
methods:
  - {label: VH, preset: intersection/vh-fast}
  - {label: HL, preset: intersection/hl-fast}
  - {label: SL, preset: intersection/sl-fast}
  - {label: SSL, preset: intersection/ssl-fast}
types: ["a,na", "na,a", "na,na"]
seeds: [0]
budget: {preset: true}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
  - {label: xp, n: 500, domain: xp, seed: 2000, dt: 0.02}
