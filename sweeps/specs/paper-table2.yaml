# Table II of the paper: Case 1 (a,a), X_GT, avoidable collisions of HL, SL and SSL with the activations relu,
# sine (the paper's "sin", SIREN) and gelu (named in its text), and of HL with the L1 boundary norm (the
# reference's and `hl-fast`'s HL use L2; the paper's Table II uses L1 for its activation columns, so HL's
# activation cells here use L1 too, and HL-L1 is their tanh cell); each on its full `fast` schedule
# (budget: preset, the paper's protocol), tested on the same 600 X_GT starts as Table I. SL's and SSL's tanh
# cells and HL's L2 cell are paper-table1's (a,a) runs: `nashlab paper` reports both specs together. Three
# seeds, as every Case 1 (a,a) cell of the paper specs, so no cell hangs on one seed: 30 cells, about 15-18
# CPU-hours here (three times a seed's 10 cells: about 5 hours, HL and SL 35-40 minutes a cell, SSL 5-7; seed
# 0's took 6.0 with other work beside them, docs/results/table2); rerunning resumes,
# and `nashlab paper` on a study begun with seed 0 alone keeps its cells and trains the other seeds. (The
# sweeps table2-activation and table2-boundary-norm search the same axes at an equal step budget, scored
# on a validation set; they do not fill Table II.)
kind: comparison
name: paper-table2
description: Table II, Case 1 (a,a), activations relu/sine/gelu x HL/SL/SSL and HL's L1 boundary norm
game: intersection
methods:
  - {label: HL-relu, preset: intersection/hl-fast, overrides: {network.activation: relu, method.boundary_norm: l1}}
  - {label: HL-sine, preset: intersection/hl-fast, overrides: {network.activation: sine, method.boundary_norm: l1}}
  - {label: HL-gelu, preset: intersection/hl-fast, overrides: {network.activation: gelu, method.boundary_norm: l1}}
  - {label: SL-relu, preset: intersection/sl-fast, overrides: {network.activation: relu}}
  - {label: SL-sine, preset: intersection/sl-fast, overrides: {network.activation: sine}}
  - {label: SL-gelu, preset: intersection/sl-fast, overrides: {network.activation: gelu}}
  - {label: SSL-relu, preset: intersection/ssl-fast, overrides: {network.activation: relu}}
  - {label: SSL-sine, preset: intersection/ssl-fast, overrides: {network.activation: sine}}
  - {label: SSL-gelu, preset: intersection/ssl-fast, overrides: {network.activation: gelu}}
  - {label: HL-L1, preset: intersection/hl-fast, overrides: {method.boundary_norm: l1}}
types: ["a,a"]
seeds: [0, 1, 2]
budget: {preset: true}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
