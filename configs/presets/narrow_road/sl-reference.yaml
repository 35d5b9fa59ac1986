# Supervised learning (SL), Case 2 (narrow road): the reference schedule (docs/reference-protocol.md#narrow-road-learning).
# 100 000 full-batch steps on every training trajectory (the reference: 1 450 trajectories, 89.9 k player
# rows), E_v / 40 + E_lambda / 500 (8 costate components per player), s = 1.
description: SL, narrow road, reference schedule
game: {name: narrow_road}
network: {width: 64, depth: 4, activation: tanh, output_scale: 1.0, players: swap}
method:
  name: supervised
  normalisers: {value: 40, costate: 500}
data:
  supervised_batch: null
  collocation_points: 0
optimiser:
  learning_rate: 2.0e-5
trainer:
  max_steps: 100000
  validate_every_steps: 1000
  checkpoint_every_steps: 1000
