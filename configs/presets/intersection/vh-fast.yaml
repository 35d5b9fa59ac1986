# Value hardening, Case 1 (a,a), with the changes of intersection/ssl-fast: the reference's 50 gamma values
# 0.001 -> 5, 240 steps each (12 000 in all); pre-training (50 steps) and the window's growth (190 steps)
# inside the first gamma step, as in the reference; cosine learning rate over the whole run.
extends: intersection/vh-reference
description: VH, intersection (a,a), fast schedule for a 2-core CPU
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
