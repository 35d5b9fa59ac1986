# The two neighbours of hl-450s-neighbours that tied (a peak learning rate of 6e-4; minibatches of 128
# ground-truth and 128 collocation points), crossed, and the learning rate pushed one step further: does either
# direction, or both together, reach fewer avoidable collisions than hl-450s inside the default comparison's
# 450 s, ground truth charged? Trial 0 is hl-450s itself, measured in the same run as the others (the VM's pace
# drifts between hours, and a seconds budget buys what the machine gives). The four trials are the 2 x 2 grid of
# peak learning rate (6e-4, 1.2e-3) and batches (256/256, 128/128). Each trains three seeds and is scored on its
# worst, on 400 X_GT validation starts (seed 3000, twice hl-450s-neighbours' 200: both tied trials there reached
# 0 / 0 / 1.0%, two starts in 200), disjoint from the training pool (seed 0) and from the comparisons' test sets.
# Cost: 4 trials x 3 seeds of 450 s, about 40 minutes with two workers here; rerunning resumes.
kind: sweep
name: hl-450s-rate-and-batches
description: hl-450s against a higher peak learning rate and smaller batches, crossed, inside 450 s, worst of three seeds
base: intersection/hl-450s
types: a,a
data: {n: 1000, domain: gt, seed: 0}
validation: {n: 400, domain: gt, seed: 3000, dt: 0.02}
search_space:
  optimiser.learning_rate.start: {kind: choice, values: [6.0e-4, 1.2e-3]}
  data.supervised_batch: {kind: choice, values: [256, 128]}
  data.collocation_points: {kind: choice, values: [256, 128]}
sampler: {name: tpe, seed: 0}
pruner: {name: none}
objectives:
  - {metric: avoidable_collision_rate}
trials: 4
first_trials:
  - {optimiser.learning_rate.start: 6.0e-4, data.supervised_batch: 256, data.collocation_points: 256}
  - {optimiser.learning_rate.start: 6.0e-4, data.supervised_batch: 128, data.collocation_points: 128}
  - {optimiser.learning_rate.start: 1.2e-3, data.supervised_batch: 256, data.collocation_points: 256}
  - {optimiser.learning_rate.start: 1.2e-3, data.supervised_batch: 128, data.collocation_points: 128}
budget: {seconds: 450}
ground_truth: {max_share: 0.5, min_trajectories: 50}
seeds: [0, 1, 2]
seed_aggregate: worst
