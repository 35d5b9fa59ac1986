# The paper's 1-D toy (docs/reference-protocol.md#toy), value hardening: the source width a steps through 80 values 0.5 -> 1e-6,
# 3 000 steps each, warm-started; 300 points per step, 80 at the boundary, the rest uniform; 1-6-6-1 tanh.
# Differs from the reference toy script: no extra importance samples in [-a, a] and no switch-off of the
# residual below a = 0.05 (the paper's point is that without them hardening loses its informative samples).
description: toy, VH (without the reference's importance sampling)
game: {name: toy}
network: {width: 6, depth: 2, activation: tanh, output_scale: 1.0}
method:
  name: value_hardening
  boundary_norm: l1
  normalisers: {boundary: 1, hji: 1}
  hardening_gamma: {kind: linear, start: 0.5, end: 1.0e-6, n_values: 80, steps_per_value: 3000}
data:
  collocation_points: 300
  terminal_points: 80
  time_window: {start_step: 0, growth_steps: 1}
  validation_collocation_points: 256
optimiser: {learning_rate: 2.0e-3}
trainer: {max_steps: 240000, validate_every_steps: 3000, checkpoint_every_steps: 3000, log_every_steps: 50}
