# The spec behind part 3 of docs/results/paper-table2.md: the three paper-table2 cells that part 2's run did
# not finish (HL-L1 with gelu, SL with sine and gelu), seed 0. HL first (the longest cell), so that the two
# SL cells share the second worker while it runs.
kind: comparison
name: paper-table2-part3
description: paper-table2, seed 0, HL-L1 with gelu and SL with sine and gelu
game: intersection
methods:
  - {label: HL-gelu, preset: intersection/hl-fast, overrides: {network.activation: gelu, method.boundary_norm: l1}}
  - {label: SL-sine, preset: intersection/sl-fast, overrides: {network.activation: sine}}
  - {label: SL-gelu, preset: intersection/sl-fast, overrides: {network.activation: gelu}}
types: ["a,a"]
seeds: [0]
budget: {preset: true}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
