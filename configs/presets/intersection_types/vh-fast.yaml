# Value hardening on the parametric Case 1 (types in the state): intersection/vh-fast's former schedule (50
# gamma values 0.001 -> 5, 240 steps each; Case 1 needed 960 a level, `--steps 48000`, not measured here) with
# collocation over every type pair (theta in [1, 5]). No ground truth.
description: VH, parametric intersection (types in the state), fast schedule for a 2-core CPU
game: {name: intersection_types}
network: {width: 64, depth: 4, activation: tanh, output_scale: 0.1, players: swap}
method:
  name: value_hardening
  boundary_norm: l1
  normalisers: {boundary: 10, hji: 200}
  hardening_gamma: {kind: linear, start: 0.001, end: 5.0, n_values: 50, steps_per_value: 240}
data:
  collocation_points: 2048
  terminal_points: 33
  time_window: {start_step: 50, growth_steps: 190}
optimiser:
  learning_rate: {kind: cosine, start: 1.0e-3, end: 1.0e-5, steps: 12000}
trainer: {max_steps: 12000, validate_every_steps: 500, checkpoint_every_steps: 1000, cpu_threads: 1}
