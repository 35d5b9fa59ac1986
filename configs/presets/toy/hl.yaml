# The paper's 1-D toy (docs/reference-protocol.md#toy), hybrid: 1 000 SL steps, then SL + boundary + residual terms (unit
# normalisers, L1) on the two SL points plus the two SSL points; 20 000 steps in all. Expected: the jump.
description: toy, HL
game: {name: toy, params: {a: 1.0e-7}}
network: {width: 4, depth: 2, activation: tanh, output_scale: 1.0}
method:
  name: hybrid
  supervised_steps: 1000
  boundary_norm: l1
  normalisers: {value: 1, costate: 1, boundary: 1, hji: 1}
data:
  collocation_points: 2
  terminal_points: 1
  time_window: {start_step: 1000, growth_steps: 1}
  validation_collocation_points: 256
optimiser: {learning_rate: 2.0e-3}
trainer: {max_steps: 20000, validate_every_steps: 1000, checkpoint_every_steps: 1000, log_every_steps: 50}
