# Supervised learning (SL), Case 1, types (a,a): the reference schedule (docs/reference-protocol.md#normalisation to #supervised).
# 100 000 full-batch iterations on every training trajectory (the reference: 1 700 trajectories,
# 105.4 k player rows), Adam lr 2e-5, E_v / 40 + E_lambda / 120 (sums over points, not means), s = 1.
# The other type configurations: this preset with --types a,na, na,a or na,na (types.yaml: their s, normalisers).
description: SL, intersection (a,a), reference schedule
game:
  name: intersection
  params: {types: [a, a]}
network: {width: 64, depth: 4, activation: tanh, output_scale: 1.0, players: swap}
method:
  name: supervised
  normalisers: {value: 40, costate: 120}
data:
  supervised_batch: null
  collocation_points: 0
optimiser:
  learning_rate: 2.0e-5
trainer:
  max_steps: 100000
  validate_every_steps: 1000
  checkpoint_every_steps: 1000
