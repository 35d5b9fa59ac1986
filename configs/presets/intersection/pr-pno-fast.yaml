# Pontryagin rollouts with the further ingredients of the Pontryagin Neural Operator (PNO) on, Case 1 (a,a), no
# ground truth (modules/pontryagin.py, docs/learning.md "Pontryagin rollouts"): pr-fast plus
#   - the HJI residual and terminal value on 1 024 collocation points a step (32 at t = T), the time window
#     growing from step 1 000 over 6 000 steps (HL's normalisers: hji 200, boundary 15);
#   - 1 000 steps of pre-training on the terminal value and costate alone;
#   - rollout starts drawn uniformly in X_GT (re-drawn by their HJI residual instead, residual_resample: true,
#     the value error was twice as large and no start was safer; drawn over the whole HJ domain, start_domain: hj,
#     the network never met the collision: 82% on every seed; docs/results/pr-ingredients);
#   - fitted targets: each set of 64 rollouts is fitted for 10 steps before new ones are drawn;
#   - the costate error weighted 10x the value error (normalisers 4 and 40; pr-fast: 120 and 40).
# The ablation sweeps/specs/pr-ingredients.yaml (each ingredient off in turn, three seeds, 450 s a cell) chose it.
extends: intersection/pr-fast
description: PR with PNO's ingredients (HJI terms, terminal pre-training, fitted targets, the costate weighted 10x)
method:
  normalisers: {value_rollout: 40, costate_rollout: 4, hji: 200, boundary: 15, boundary_costate: 4}
  target_refresh_steps: 10
  pretrain_steps: 1000
data:
  collocation_points: 1024
  terminal_points: 32
  time_window: {start_step: 1000, growth_steps: 6000}
