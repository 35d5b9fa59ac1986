# Pontryagin rollouts on the parametric Case 1 (types in the state): starts drawn with the types anywhere in
# [1, 5], so one model serves every type pair without ground truth; intersection/pr-fast's schedule.
description: PR, parametric intersection (types in the state), fast schedule for a 2-core CPU
game: {name: intersection_types}
network: {width: 64, depth: 4, activation: tanh, output_scale: 1.0, players: swap}
method:
  name: pontryagin
  normalisers: {value_rollout: 40, costate_rollout: 120}
  rollout_starts: 64
  rollout_steps: 30
  start_domain: gt
data: {collocation_points: 0}
optimiser:
  learning_rate: {kind: cosine, start: 0.001, end: 1.0e-05, steps: 12000}
trainer: {max_steps: 12000, validate_every_steps: 500, checkpoint_every_steps: 1000, cpu_threads: 1}
