# Hybrid learning (HL), Case 2: the reference schedule (docs/reference-protocol.md#narrow-road-learning), the player swap done right
# (docs/reference-protocol.md#narrow-road-bugs, bug 3). 100 000 SL steps (E_v / 40 + E_lambda / 500), then 100 000 steps adding
# ||D||_2 / 15 + sum|r| / 1000 on 30 000 collocation points per step (1 000 at t = T), K = 100 000. s = 1.
description: HL, narrow road, reference schedule
game: {name: narrow_road}
network: {width: 64, depth: 4, activation: tanh, output_scale: 1.0, players: swap}
method:
  name: hybrid
  supervised_steps: 100000
  boundary_norm: l2
  normalisers: {value: 40, costate: 500, boundary: 15, hji: 1000}
data:
  supervised_batch: null
  collocation_points: 30000
  terminal_points: 1000
  time_window: {start_step: 100000, growth_steps: 100000}
optimiser:
  learning_rate: 2.0e-5
trainer:
  max_steps: 200000
  validate_every_steps: 1000
  checkpoint_every_steps: 1000
