# Value hardening's schedule, which the paper did not tune: how many gamma levels, how hard the last one,
# linear or geometric spacing, and the learning rate. Two objectives (value error and closed-loop safety):
# NSGA-II keeps the Pareto front.
kind: sweep
name: vh-hardening
description: VH hardening schedule (levels, gamma range, spacing) and learning rate, Case 1 (a,a)
base: intersection/vh-fast
types: a,a
validation: {n: 200, domain: gt, seed: 3000, dt: 0.02}
search_space:
  hardening.levels: {kind: int, low: 5, high: 60}
  hardening.gamma_start: {kind: float, low: 0.001, high: 0.5, log: true}
  hardening.gamma_end: {kind: float, low: 2.0, high: 50.0, log: true}
  hardening.spacing: {kind: choice, values: [linear, geometric]}
  optimiser.learning_rate: {kind: choice, values: [1.0e-3, 3.0e-4, 1.0e-4]}
sampler: {name: nsga2, seed: 0}
objectives:
  - {metric: value_mae}
  - {metric: avoidable_collision_rate}
trials: 24
budget: {steps: 24000}
