# Time to quality for VH (value hardening), whose outcome is bimodal by seed at the default comparison's
# budget (a seed collides on under 1% or on 82% of the test starts): the hardening schedule, learning rate,
# collocation batch, time window, width and activation that reach the fewest avoidable collisions in 450 s of
# wall-clock, each trial trained on three seeds and scored on its worst. VH trains on no ground truth, so the
# whole budget trains. Scored on 200 X_GT starts of seed 3000, disjoint from the comparisons' test sets (seeds
# 1000, 2000). The first trial is intersection/vh-fast's own settings, the configuration the others must beat.
# Cost: 8 trials took 78 minutes with two workers on the 2-core machine (docs/results/vh-time-to-quality);
# rerunning resumes.
kind: sweep
name: vh-time-to-quality
description: VH hardening schedule and batches that reach quality inside 450 s, worst of three seeds, Case 1 (a,a)
base: intersection/vh-fast
types: a,a
validation: {n: 200, domain: gt, seed: 3000, dt: 0.02}
search_space:
  hardening.levels: {kind: int, low: 5, high: 50}
  hardening.gamma_start: {kind: float, low: 0.001, high: 0.5, log: true}
  hardening.gamma_end: {kind: float, low: 2.0, high: 20.0, log: true}
  hardening.spacing: {kind: choice, values: [linear, geometric]}
  data.collocation_points: {kind: choice, values: [512, 1024, 2048, 4096]}
  data.time_window.growth_steps: {kind: choice, values: [760, 5000, 15000]}
  optimiser.learning_rate.start: {kind: choice, values: [3.0e-3, 1.0e-3, 3.0e-4]}
  network.width: {kind: choice, values: [32, 64, 128]}
  network.activation: {kind: choice, values: [tanh, gelu]}  # GELU carried hl-time-to-quality's best trial
sampler: {name: tpe, seed: 0}
pruner: {name: none}
objectives:
  - {metric: avoidable_collision_rate}
trials: 8
first_trials:
  - {hardening.levels: 50, hardening.gamma_start: 0.001, hardening.gamma_end: 5.0, hardening.spacing: linear,
     data.collocation_points: 2048, data.time_window.growth_steps: 760, optimiser.learning_rate.start: 1.0e-3,
     network.width: 64, network.activation: tanh}
budget: {seconds: 450}
seeds: [0, 1, 2]
seed_aggregate: worst
