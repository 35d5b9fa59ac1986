# Hybrid learning, Case 2, with the changes of intersection/hl-fast (minibatches of 1 024 ground-truth and
# 1 024 collocation points, 32 at t = T; cosine learning rate 1e-3 -> 1e-5; 9 000 SL + 3 000 hybrid steps;
# one CPU thread). Not tuned on Case 2 ground truth.
extends: narrow_road/hl-reference
description: HL, narrow road, fast schedule for a 2-core CPU
method:
  supervised_steps: 9000
data:
  supervised_batch: 1024
  collocation_points: 1024
  terminal_points: 32
  time_window: {start_step: 9000, growth_steps: 1500}
optimiser:
  learning_rate: {kind: cosine, start: 1.0e-3, end: 1.0e-5, steps: 12000}
trainer:
  max_steps: 12000
  validate_every_steps: 500
  checkpoint_every_steps: 1000
  cpu_threads: 1
