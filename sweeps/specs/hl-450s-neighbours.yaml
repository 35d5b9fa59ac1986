# One change at a time around hl-time-to-quality's best configuration (hl-450s as it was before this study):
# does any single step away from it reach fewer avoidable collisions inside the default comparison's 450 s,
# ground truth charged? Trial 0 is that configuration, measured in the same run as its neighbours (the VM's pace
# drifts between hours, and a seconds budget buys what the machine gives). Every trial sets all five keys it
# varies, so the trials stay what they were now that the base preset holds trial 1's learning rate (tested).
# The neighbours: a peak learning rate twice as high (trial 1, which won: hl-450s now); a phase split of 0.35 or
# 0.65 supervised (the hybrid phase's steps cost about 1.5x a supervised one); minibatches of 128 ground-truth
# and 128 collocation points (more, cheaper steps); a time window that grows over twice as many steps. Each
# trial trains three seeds and is scored on its worst, on the 200 X_GT validation starts of hl-time-to-quality
# (seed 3000), disjoint from the training pool (seed 0) and from the comparisons' test sets.
# Cost: 6 trials x 3 seeds of 450 s, 56 minutes with two workers here (docs/results/hl-450s-neighbours);
# rerunning resumes.
kind: sweep
name: hl-450s-neighbours
description: one change at a time around hl-450s inside 450 s with ground truth charged, worst of three seeds
base: intersection/hl-450s
types: a,a
data: {n: 1000, domain: gt, seed: 0}
validation: {n: 200, domain: gt, seed: 3000, dt: 0.02}
search_space:
  optimiser.learning_rate.start: {kind: choice, values: [3.0e-4, 6.0e-4]}
  hybrid.supervised_share: {kind: choice, values: [0.5, 0.35, 0.65]}
  data.supervised_batch: {kind: choice, values: [256, 128]}
  data.collocation_points: {kind: choice, values: [256, 128]}
  data.time_window.growth_steps: {kind: choice, values: [15000, 30000]}
sampler: {name: tpe, seed: 0}
pruner: {name: none}
objectives:
  - {metric: avoidable_collision_rate}
trials: 6
first_trials:
  - {optimiser.learning_rate.start: 3.0e-4, hybrid.supervised_share: 0.5, data.supervised_batch: 256,
     data.collocation_points: 256, data.time_window.growth_steps: 15000}
  - {optimiser.learning_rate.start: 6.0e-4, hybrid.supervised_share: 0.5, data.supervised_batch: 256,
     data.collocation_points: 256, data.time_window.growth_steps: 15000}
  - {optimiser.learning_rate.start: 3.0e-4, hybrid.supervised_share: 0.65, data.supervised_batch: 256,
     data.collocation_points: 256, data.time_window.growth_steps: 15000}
  - {optimiser.learning_rate.start: 3.0e-4, hybrid.supervised_share: 0.35, data.supervised_batch: 256,
     data.collocation_points: 256, data.time_window.growth_steps: 15000}
  - {optimiser.learning_rate.start: 3.0e-4, hybrid.supervised_share: 0.5, data.supervised_batch: 128,
     data.collocation_points: 128, data.time_window.growth_steps: 15000}
  - {optimiser.learning_rate.start: 3.0e-4, hybrid.supervised_share: 0.5, data.supervised_batch: 256,
     data.collocation_points: 256, data.time_window.growth_steps: 30000}
budget: {seconds: 450}
ground_truth: {max_share: 0.5, min_trajectories: 50}
seeds: [0, 1, 2]
seed_aggregate: worst
