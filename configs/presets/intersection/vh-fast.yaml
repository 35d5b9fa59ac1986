# Value hardening, Case 1 (a,a), with the changes of intersection/ssl-fast: the reference's 50 gamma values
# 0.001 -> 5, 960 steps each (48 000 in all); pre-training (200 steps) and the window's growth (760 steps)
# inside the first gamma step, as in the reference; cosine learning rate over the whole run. 960 steps a
# level is what makes VH collision-aware here: at 240 a level (12 000 steps, this preset before, now
# `--steps 12000`) it learns SSL's collision-unaware value (82% avoidable collisions on X_GT); at 960 it
# ends at 0.50-1.17% on three seeds (docs/results/value-hardening/).
extends: intersection/vh-reference
description: VH, intersection (a,a), fast schedule for a 2-core CPU
method:
  hardening_gamma: {kind: linear, start: 0.001, end: 5.0, n_values: 50, steps_per_value: 960}
data:
  collocation_points: 2048
  terminal_points: 33
  time_window: {start_step: 200, growth_steps: 760}
optimiser:
  learning_rate: {kind: cosine, start: 1.0e-3, end: 1.0e-5, steps: 48000}
trainer:
  max_steps: 48000
  validate_every_steps: 2000
  checkpoint_every_steps: 4000
  log_every_steps: 200
  cpu_threads: 1
