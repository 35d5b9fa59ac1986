# Self-supervised learning on the parametric Case 1 (types in the state): intersection/ssl-fast's schedule,
# with the collocation points drawn in X_HJ whose theta ranges are [1, 5], so the HJI residual is driven
# over every type pair at once. No ground truth.
description: SSL, parametric intersection (types in the state), fast schedule for a 2-core CPU
game: {name: intersection_types}
network: {width: 64, depth: 4, activation: tanh, output_scale: 0.1, players: swap}
method:
  name: self_supervised
  boundary_norm: l1
  normalisers: {boundary: 10, hji: 200}
data:
  collocation_points: 2048
  terminal_points: 33
  time_window: {start_step: 500, growth_steps: 11000}
optimiser:
  learning_rate: {kind: cosine, start: 1.0e-3, end: 1.0e-5, steps: 12000}
trainer: {max_steps: 12000, validate_every_steps: 500, checkpoint_every_steps: 1000, cpu_threads: 1}
