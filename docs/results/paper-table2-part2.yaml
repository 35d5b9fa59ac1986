# The spec behind part 2 of docs/results/paper-table2.md: paper-table2's six cells that part 1 left, HL
# (L1 boundary norm, as the paper's Table II) and SL with relu, sine and gelu, HL first (longest cells first,
# so two workers finish together).
kind: comparison
name: paper-table2-part2
description: paper-table2, seed 0, HL-L1 and SL with relu, sine and gelu
game: intersection
methods:
  - {label: HL-relu, preset: intersection/hl-fast, overrides: {network.activation: relu, method.boundary_norm: l1}}
  - {label: HL-sine, preset: intersection/hl-fast, overrides: {network.activation: sine, method.boundary_norm: l1}}
  - {label: HL-gelu, preset: intersection/hl-fast, overrides: {network.activation: gelu, method.boundary_norm: l1}}
  - {label: SL-relu, preset: intersection/sl-fast, overrides: {network.activation: relu}}
  - {label: SL-sine, preset: intersection/sl-fast, overrides: {network.activation: sine}}
  - {label: SL-gelu, preset: intersection/sl-fast, overrides: {network.activation: gelu}}
types: ["a,a"]
seeds: [0]
budget: {preset: true}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
