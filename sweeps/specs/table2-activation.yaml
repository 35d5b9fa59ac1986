# Table II (left) of the paper: the activation ablation. HL with tanh, relu, sine and gelu as published,
# SL and SSL beside it; Case 1 (a,a). Every combination once (grid): 12 trials.
kind: sweep
name: table2-activation
description: activation x method (HL as published, SL and SSL beside it), Case 1 (a,a)
base: intersection/hl-fast
types: a,a
data: {n: 1000, domain: gt, seed: 0}
validation: {n: 200, domain: gt, seed: 3000, dt: 0.02}
search_space:
  preset: {kind: choice, values: [intersection/hl-fast, intersection/sl-fast, intersection/ssl-fast]}
  network.activation: {kind: choice, values: [tanh, relu, sine, gelu]}
sampler: {name: grid}
objectives:
  - {metric: avoidable_collision_rate}
trials: 12
budget: {steps: 24000}
