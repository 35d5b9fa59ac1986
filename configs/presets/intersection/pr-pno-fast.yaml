# Pontryagin rollouts with the further ingredients of the Pontryagin Neural Operator (PNO) on, Case 1 (a,a), no
# ground truth (modules/pontryagin.py, docs/learning.md "Pontryagin rollouts"): pr-fast plus
#   - the HJI residual and terminal value on 1 024 collocation points a step (32 at t = T), the time window
#     growing from step 1 000 over 6 000 steps (HL's normalisers: hji 200, boundary 15);
#   - 1 000 steps of pre-training on the terminal value and costate alone;
#   - rollout starts in X_GT re-drawn by their HJI residual (drawn over the whole HJ domain instead,
#     start_domain: hj, it collided on 82% of the test starts: docs/results/pontryagin);
#   - fitted targets: each set of 64 rollouts is fitted for 10 steps before new ones are drawn;
#   - the costate error weighted 10x the value error (normalisers 4 and 40; pr-fast: 120 and 40).
# Untuned: the ablation sweeps/specs/pr-ingredients.yaml says which ingredients carry the safety.
extends: intersection/pr-fast
description: PR with PNO's ingredients (HJI terms, terminal pre-training, residual re-drawn starts, fitted targets)
method:
  normalisers: {value_rollout: 40, costate_rollout: 4, hji: 200, boundary: 15, boundary_costate: 4}
  residual_resample: true
  target_refresh_steps: 10
  pretrain_steps: 1000
data:
  collocation_points: 1024
  terminal_points: 32
  time_window: {start_step: 1000, growth_steps: 6000}
