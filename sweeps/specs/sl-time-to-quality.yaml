# Time to quality for SL (supervised learning on PMP trajectories): which batch, learning rate and network reach
# the fewest avoidable collisions inside the default comparison's budget, 450 s of wall-clock with the ground
# truth charged (SL buys its trajectories out of the budget, as in `nashlab compare compare-default`). Each
# trial trains its configuration on three seeds and is scored on its worst one. Scored on 200 X_GT starts of
# seed 3000, disjoint from the training pool (seed 0) and from the comparisons' test sets (seeds 1000, 2000).
# The first trial is intersection/sl-fast's own settings, the configuration the others must beat.
# Cost: 8 trials took 74 minutes with two workers on the 2-core machine (docs/results/sl-time-to-quality);
# rerunning resumes.
kind: sweep
name: sl-time-to-quality
description: SL batch, learning rate and network that reach quality inside 450 s with ground truth charged, worst of three seeds, Case 1 (a,a)
base: intersection/sl-fast
types: a,a
data: {n: 1000, domain: gt, seed: 0}
validation: {n: 200, domain: gt, seed: 3000, dt: 0.02}
search_space:
  data.supervised_batch: {kind: choice, values: [256, 512, 1024, 2048]}
  optimiser.learning_rate.start: {kind: choice, values: [3.0e-3, 1.0e-3, 3.0e-4]}
  network.width: {kind: choice, values: [32, 64, 128]}
  network.depth: {kind: int, low: 2, high: 5}
  network.activation: {kind: choice, values: [tanh, gelu]}
sampler: {name: tpe, seed: 0}
pruner: {name: none}
objectives:
  - {metric: avoidable_collision_rate}
trials: 8
first_trials:
  - {data.supervised_batch: 1024, optimiser.learning_rate.start: 1.0e-3, network.width: 64, network.depth: 4,
     network.activation: tanh}
budget: {seconds: 450}
ground_truth: {max_share: 0.5, min_trajectories: 50}
seeds: [0, 1, 2]
seed_aggregate: worst
