# How much ground truth HL should buy inside the default comparison's budget: 450 s of wall-clock a run with the
# recorded solver seconds of its PMP trajectories charged (`nashlab compare compare-default`). A seconds budget
# buys the most trajectories that cost at most half of it, 1 000 for Case 1 (a,a) on this machine, which pays
# 20-25% of the 450 s; a preset's `data.max_trajectories` caps what it buys, and the seconds it does not pay
# for train. This study trades the two on intersection/hl-450s (the best of hl-time-to-quality): a quarter,
# half, three quarters or all of the pool (every value a first trial), the rest of the preset as it is. Each
# trial trains on three seeds and is scored on its worst, on 200 X_GT starts of seed 3000, disjoint from the
# training pool (seed 0) and from the comparisons' test sets (seeds 1000, 2000).
# Cost: 4 trials x 3 seeds at 450 s, about 36 minutes with two workers on the 2-core machine
# (`nashlab sweep hl-ground-truth-share --workers 2 --threads 1`); rerunning resumes. Results:
# docs/results/hl-ground-truth-share/.
kind: sweep
name: hl-ground-truth-share
description: HL's trajectories bought against the steps they cost inside 450 s with ground truth charged, worst of three seeds, Case 1 (a,a)
base: intersection/hl-450s
types: a,a
data: {n: 1000, domain: gt, seed: 0}
validation: {n: 200, domain: gt, seed: 3000, dt: 0.02}
search_space:
  data.max_trajectories: {kind: choice, values: [250, 500, 750, 1000]}
sampler: {name: tpe, seed: 0}
pruner: {name: none}
objectives:
  - {metric: avoidable_collision_rate}
trials: 4
first_trials:
  - {data.max_trajectories: 1000}
  - {data.max_trajectories: 250}
  - {data.max_trajectories: 500}
  - {data.max_trajectories: 750}
budget: {seconds: 450}
ground_truth: {max_share: 0.5, min_trajectories: 50}
seeds: [0, 1, 2]
seed_aggregate: worst
