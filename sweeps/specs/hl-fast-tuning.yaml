# Tuning intersection/hl-fast: learning rate, rows per step, network size and the share of supervised
# steps. TPE with median pruning on the learner's validation value error.
kind: sweep
name: hl-fast-tuning
description: hl-fast learning rate, batch sizes, width and depth, Case 1 (a,a)
base: intersection/hl-fast
types: a,a
data: {n: 1000, domain: gt, seed: 0}
validation: {n: 200, domain: gt, seed: 3000, dt: 0.02}
search_space:
  optimiser.learning_rate: {kind: choice, values: [3.0e-3, 1.0e-3, 3.0e-4]}
  data.supervised_batch: {kind: int, low: 256, high: 2048, log: true}
  data.collocation_points: {kind: int, low: 256, high: 2048, log: true}
  network.width: {kind: choice, values: [32, 64, 128]}
  network.depth: {kind: int, low: 2, high: 5}
sampler: {name: tpe, seed: 0}
pruner: {name: median, startup_trials: 3, warmup_reports: 1, metric: val/value_mae}
objectives:
  - {metric: value_mae}
trials: 30
budget: {steps: 24000}
