# Table II (right) of the paper: the HL boundary norm, L1 against L2, Case 1 (a,a), three seeds each.
kind: sweep
name: table2-boundary-norm
description: HL terminal-condition norm L1 vs L2, Case 1 (a,a)
base: intersection/hl-fast
types: a,a
data: {n: 1000, domain: gt, seed: 0}
validation: {n: 200, domain: gt, seed: 3000, dt: 0.02}
search_space:
  method.boundary_norm: {kind: choice, values: [l1, l2]}
  trainer.seed: {kind: choice, values: [0, 1, 2]}
sampler: {name: grid}
objectives:
  - {metric: avoidable_collision_rate}
trials: 6
budget: {steps: 24000}
