# Supervised learning on the parametric Case 1 (types in the state): intersection/sl-fast's schedule.
description: SL, parametric intersection (types in the state), fast schedule for a 2-core CPU
game: {name: intersection_types}
network: {width: 64, depth: 4, activation: tanh, output_scale: 1.0, players: swap}
method:
  name: supervised
  normalisers: {value: 40, costate: 120}
data: {supervised_batch: 1024, collocation_points: 0}
optimiser:
  learning_rate: {kind: cosine, start: 0.001, end: 1.0e-05, steps: 120000}
trainer: {max_steps: 120000, validate_every_steps: 5000, checkpoint_every_steps: 5000, cpu_threads: 1}
