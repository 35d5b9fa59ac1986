# Hybrid learning on the parametric Case 1 (the types theta1, theta2 in the state, anywhere in [1, 5]): one
# model for every type pair. intersection/hl-fast's schedule, normalisers and output scale ((a,a)'s),
# untuned for the other pairs; ground truth over the type range: nashlab generate intersection_types --domain gt.
description: HL, parametric intersection (types in the state), fast schedule for a 2-core CPU
game: {name: intersection_types}
network: {width: 64, depth: 4, activation: tanh, output_scale: 1.0, players: swap}
method:
  name: hybrid
  supervised_steps: 90000
  boundary_norm: l2
  normalisers: {value: 40, costate: 120, boundary: 15, hji: 200}
data:
  supervised_batch: 1024
  collocation_points: 1024
  terminal_points: 32
  time_window: {start_step: 90000, growth_steps: 15000}
optimiser:
  learning_rate: {kind: cosine, start: 0.001, end: 1.0e-05, steps: 120000}
trainer: {max_steps: 120000, validate_every_steps: 5000, checkpoint_every_steps: 5000, cpu_threads: 1}
