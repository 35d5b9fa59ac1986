# Self-supervised learning, Case 2, with the changes of intersection/ssl-fast (2 048 collocation points per
# step, 33 at t = T; cosine learning rate 1e-3 -> 1e-5; 12 000 steps, 500 boundary-only, then the window grows
# over 11 000; one CPU thread). Not tuned on Case 2.
extends: narrow_road/ssl-reference
description: SSL, narrow road, fast schedule for a 2-core CPU
data:
  collocation_points: 2048
  terminal_points: 33
  time_window: {start_step: 500, growth_steps: 11000}
optimiser:
  learning_rate: {kind: cosine, start: 1.0e-3, end: 1.0e-5, steps: 12000}
trainer:
  max_steps: 12000
  validate_every_steps: 500
  checkpoint_every_steps: 1000
  cpu_threads: 1
