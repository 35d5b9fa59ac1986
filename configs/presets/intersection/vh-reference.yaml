# Value hardening (VH), Case 1, types (a,a): the reference schedule (docs/reference-protocol.md#hardening).
# The SSL loss and sampler (61 000 points, 1 000 at t = T, L1 Dirichlet, s = 0.1) with the collision
# penalty's sigmoid shape gamma stepping through 50 evenly spaced values 0.001 -> 5, 5 400 steps each
# (270 000 in all), warm-started (one continuous run keeps the Adam state). Pre-training (1 000 steps) and
# the window's growth (K = 4 400) happen inside the first gamma step only, as in the reference.
# The other type configurations: this preset with --types a,na, na,a or na,na (types.yaml: their s, normalisers).
description: VH, intersection (a,a), reference schedule
game:
  name: intersection
  params: {types: [a, a]}
network: {width: 64, depth: 4, activation: tanh, output_scale: 0.1, players: swap}
method:
  name: value_hardening
  boundary_norm: l1
  normalisers: {boundary: 10, hji: 200}
  hardening_gamma: {kind: linear, start: 0.001, end: 5.0, n_values: 50, steps_per_value: 5400}
data:
  collocation_points: 61000
  terminal_points: 1000
  time_window: {start_step: 1000, growth_steps: 4400}
optimiser:
  learning_rate: 2.0e-5
trainer:
  max_steps: 270000
  validate_every_steps: 1000
  checkpoint_every_steps: 1000
