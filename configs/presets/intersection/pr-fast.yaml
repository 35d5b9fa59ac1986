# Pontryagin rollouts (PR), Case 1 (a,a), no ground truth: each step rolls 64 starts from X_GT over the 3 s
# horizon in 30 steps of 0.1 s under the network's own feedback controls, integrates both players' costates
# and values backward along them, and fits the network's gradients and values to those (modules/pontryagin.py).
# The SL normalisers' ratio (value 40, costate 120), s = 1, cosine learning rate 1e-3 -> 1e-5, one CPU thread.
description: PR (Pontryagin rollouts), intersection (a,a), fast schedule for a 2-core CPU
game:
  name: intersection
  params: {types: [a, a]}
network: {width: 64, depth: 4, activation: tanh, output_scale: 1.0, players: swap}
method:
  name: pontryagin
  normalisers: {value_rollout: 40, costate_rollout: 120}
  rollout_starts: 64
  rollout_steps: 30
  start_domain: gt
data:
  collocation_points: 0
optimiser:
  learning_rate: {kind: cosine, start: 1.0e-3, end: 1.0e-5, steps: 12000}
trainer:
  max_steps: 12000
  validate_every_steps: 500
  checkpoint_every_steps: 1000
  cpu_threads: 1
