# The spec behind part 1 of docs/results/paper-table2.md: the cells of paper-table2 one session could afford
# beside other runs (HL with the L1 boundary norm and SSL with each activation), longest first.
kind: comparison
name: paper-table2-part1
description: paper-table2, seed 0, HL-L1 and SSL with relu, sine and gelu
game: intersection
methods:
  - {label: HL-L1, preset: intersection/hl-fast, overrides: {method.boundary_norm: l1}}
  - {label: SSL-relu, preset: intersection/ssl-fast, overrides: {network.activation: relu}}
  - {label: SSL-sine, preset: intersection/ssl-fast, overrides: {network.activation: sine}}
  - {label: SSL-gelu, preset: intersection/ssl-fast, overrides: {network.activation: gelu}}
types: ["a,a"]
seeds: [0]
budget: {preset: true}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
