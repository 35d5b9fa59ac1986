# Time to quality for PR (Pontryagin rollouts with the PNO ingredients, intersection/pr-pno-fast), the method
# whose quality falls fastest with the steps it gets: 1.56% avoidable collisions at about 19 000 steps in 450 s
# on a fast morning (docs/results/pr-ingredients), 12.67% at 7 000-8 000 on a slow evening (compare-default).
# Its step's two costs are the HJI residual on the collocation batch (1 024 points, input gradients and a second
# backward) and the rollouts it fits (64 starts, each re-drawn every method.target_refresh_steps steps). This
# study halves or quarters each, alone and together (a 2 x 2 factorial, every cell a first trial): which buys
# the steps that matter in 450 s of wall-clock. PR trains on no ground truth, so the whole budget trains. Each
# trial trains on three seeds and is scored on its worst, on 200 X_GT starts of seed 3000, disjoint from the
# comparisons' test sets (seeds 1000, 2000). The first trial is pr-pno-fast's own settings.
# Cost: 4 trials x 3 seeds at 450 s, about 50 minutes with two workers on the 2-core machine
# (`nashlab sweep pr-time-to-quality --workers 2 --threads 1`); rerunning resumes. A copy with `trials` above 4
# lets the TPE sampler search on past the factorial.
kind: sweep
name: pr-time-to-quality
description: PR's collocation batch and rollout starts that reach quality inside 450 s, worst of three seeds, Case 1 (a,a)
base: intersection/pr-pno-fast
types: a,a
validation: {n: 200, domain: gt, seed: 3000, dt: 0.02}
search_space:
  data.collocation_points: {kind: choice, values: [256, 1024]}
  method.rollout_starts: {kind: choice, values: [32, 64]}
sampler: {name: tpe, seed: 0}
pruner: {name: none}
objectives:
  - {metric: avoidable_collision_rate}
trials: 4
first_trials:
  - {data.collocation_points: 1024, method.rollout_starts: 64}
  - {data.collocation_points: 256, method.rollout_starts: 64}
  - {data.collocation_points: 1024, method.rollout_starts: 32}
  - {data.collocation_points: 256, method.rollout_starts: 32}
budget: {seconds: 450}
seeds: [0, 1, 2]
seed_aggregate: worst
