# Hybrid learning (HL), Case 1, types (a,a): the reference schedule (docs/reference-protocol.md#data-sets, #hybrid).
# Phase 1: 100 000 steps of SL on all training trajectories (the reference: 1 000, 62 k player rows).
# Phase 2: 100 000 steps of SL + ||D||_2 / 15 + sum|r| / 200 with 30 000 collocation points per step
# (1 000 pinned at t = T), the window growing over K = 100 000 steps from the start of phase 2; the HJI
# residual covers supervised and collocation rows, the Dirichlet term collocation rows only. s = 1.
# The other type configurations: this preset with --types a,na, na,a or na,na (types.yaml: their s, normalisers).
description: HL, intersection (a,a), reference schedule
game:
  name: intersection
  params: {types: [a, a]}
network: {width: 64, depth: 4, activation: tanh, output_scale: 1.0, players: swap}
method:
  name: hybrid
  supervised_steps: 100000
  boundary_norm: l2
  normalisers: {value: 40, costate: 120, boundary: 15, hji: 200}
data:
  supervised_batch: null
  collocation_points: 30000
  terminal_points: 1000
  time_window: {start_step: 100000, growth_steps: 100000}
optimiser:
  learning_rate: 2.0e-5
trainer:
  max_steps: 200000
  validate_every_steps: 1000
  checkpoint_every_steps: 1000
