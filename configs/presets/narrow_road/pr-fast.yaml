# Pontryagin rollouts (PR), Case 2 (narrow road), no ground truth: 64 starts from X_GT rolled over the 3 s
# horizon in 30 steps of 0.1 s under the network's own feedback, costates and values integrated backward
# along them (modules/pontryagin.py); Case 2's SL normalisers (value 40, costate 500), cosine learning rate 1e-3 -> 1e-5.
description: PR (Pontryagin rollouts), narrow road, fast schedule for a 2-core CPU
game: {name: narrow_road}
network: {width: 64, depth: 4, activation: tanh, output_scale: 1.0, players: swap}
method:
  name: pontryagin
  normalisers: {value_rollout: 40, costate_rollout: 500}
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
