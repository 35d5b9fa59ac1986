# Self-supervised learning (SSL), Case 1, types (a,a): the reference schedule (docs/reference-protocol.md#data-sets, #self-supervised).
# 61 000 collocation points per step (122 k player rows), uniform in X_HJ; 10 000 boundary-only
# pre-training steps (all points at t = T), then the time window grows linearly to the full horizon over
# K = 260 000 steps with 1 000 points pinned at t = T. sum|D| / 10 + sum|r| / 200 (L1 Dirichlet), s = 0.1.
# The other type configurations: this preset with --types a,na, na,a or na,na (types.yaml: their s, normalisers).
description: SSL, intersection (a,a), reference schedule
game:
  name: intersection
  params: {types: [a, a]}
network: {width: 64, depth: 4, activation: tanh, output_scale: 0.1, players: swap}
method:
  name: self_supervised
  boundary_norm: l1
  normalisers: {boundary: 10, hji: 200}
data:
  collocation_points: 61000
  terminal_points: 1000
  time_window: {start_step: 10000, growth_steps: 260000}
optimiser:
  learning_rate: 2.0e-5
trainer:
  max_steps: 270000
  validate_every_steps: 1000
  checkpoint_every_steps: 1000
