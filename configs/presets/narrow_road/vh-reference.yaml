# Value hardening (VH), Case 2: the reference schedule (docs/reference-protocol.md#narrow-road-learning): 50 gamma values 0.001 -> 5, 7 200 steps
# each (360 000 in all); the first gamma step holds the 1 000 pre-training steps and the K = 6 200 window
# growth. SSL loss (sum|D| / 15 + sum|r| / 1000, L1), 61 000 points, 1 000 at t = T, s = 1.
description: VH, narrow road, reference schedule
game: {name: narrow_road}
network: {width: 64, depth: 4, activation: tanh, output_scale: 1.0, players: swap}
method:
  name: value_hardening
  boundary_norm: l1
  normalisers: {boundary: 15, hji: 1000}
  hardening_gamma: {kind: linear, start: 0.001, end: 5.0, n_values: 50, steps_per_value: 7200}
data:
  collocation_points: 61000
  terminal_points: 1000
  time_window: {start_step: 1000, growth_steps: 6200}
optimiser:
  learning_rate: 2.0e-5
trainer:
  max_steps: 360000
  validate_every_steps: 1000
  checkpoint_every_steps: 1000
