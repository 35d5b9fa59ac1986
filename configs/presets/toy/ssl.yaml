# The paper's 1-D toy (docs/reference-protocol.md#toy), self-supervised: per step one point at the boundary x = 1 and one uniform
# in [-1, 1]; sum|V(1)| + sum|V' - delta_a| with a = 1e-7; 1-4-4-1 tanh network, Adam lr 2e-3.
# Expected outcome (paper, Figure 1): the flat V = 0, missing the jump.
description: toy, SSL (collapses to the flat solution)
game: {name: toy, params: {a: 1.0e-7}}
network: {width: 4, depth: 2, activation: tanh, output_scale: 1.0}
method:
  name: self_supervised
  boundary_norm: l1
  normalisers: {boundary: 1, hji: 1}
data:
  collocation_points: 2
  terminal_points: 1
  time_window: {start_step: 0, growth_steps: 1}
  validation_collocation_points: 256
optimiser: {learning_rate: 2.0e-3}
trainer: {max_steps: 10000, validate_every_steps: 1000, checkpoint_every_steps: 1000, log_every_steps: 50}
