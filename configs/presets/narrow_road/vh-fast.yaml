# Value hardening, Case 2, with the changes intersection/vh-fast had at 12 000 steps (50 gamma levels 0.001 -> 5
# of 240 steps, 2 048 collocation points, 33 at t = T; cosine learning rate 1e-3 -> 1e-5; one CPU thread).
# Not tuned on Case 2; Case 1 needed 960 steps a level (`--steps 48000` here gives that; on Case 2 it still
# collides on 91.17% of the test starts, seed 0, against 99.5-100% at 240 a level).
extends: narrow_road/vh-reference
description: VH, narrow road, fast schedule for a 2-core CPU
method:
  hardening_gamma: {kind: linear, start: 0.001, end: 5.0, n_values: 50, steps_per_value: 240}
data:
  collocation_points: 2048
  terminal_points: 33
  time_window: {start_step: 50, growth_steps: 190}
optimiser:
  learning_rate: {kind: cosine, start: 1.0e-3, end: 1.0e-5, steps: 12000}
trainer:
  max_steps: 12000
  validate_every_steps: 500
  checkpoint_every_steps: 1000
  cpu_threads: 1
