# Self-supervised learning (SSL), Case 2: the reference schedule (docs/reference-protocol.md#narrow-road-learning), with the reference's
# Case-2 bugs fixed (docs/reference-protocol.md#narrow-road-bugs: each player's own lateral target, player 2's own speed costate).
# 10 000 boundary-only pre-training steps with all 61 000 points at t = T, then K = 350 000 curriculum
# steps (1 000 points pinned at t = T); sum|D| / 15 + sum|r| / 1000, L1 Dirichlet, s = 1.
description: SSL, narrow road, reference schedule
game: {name: narrow_road}
network: {width: 64, depth: 4, activation: tanh, output_scale: 1.0, players: swap}
method:
  name: self_supervised
  boundary_norm: l1
  normalisers: {boundary: 15, hji: 1000}
data:
  collocation_points: 61000
  terminal_points: 1000
  time_window: {start_step: 10000, growth_steps: 350000}
optimiser:
  learning_rate: 2.0e-5
trainer:
  max_steps: 360000
  validate_every_steps: 1000
  checkpoint_every_steps: 1000
