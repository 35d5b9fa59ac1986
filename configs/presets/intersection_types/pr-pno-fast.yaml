# Pontryagin rollouts with the Pontryagin Neural Operator's ingredients on the parametric Case 1 (both types in
# the state, drawn anywhere in [1, 5]): one model for every type pair, no ground truth. intersection_types/pr-fast
# with intersection/pr-pno-fast's ingredients and weights ((a,a)'s; untuned for the other pairs): the HJI terms on
# 1 024 collocation points (32 at t = T) with the time window growing from step 1 000 over 6 000 steps,
# 1 000 steps of terminal pre-training, starts uniform in X_GT, targets fitted for 10 steps, the
# costate error weighted 10x the value error.
extends: intersection_types/pr-fast
description: PR with PNO's ingredients, parametric intersection (types in the state), fast schedule for a 2-core CPU
method:
  normalisers: {value_rollout: 40, costate_rollout: 4, hji: 200, boundary: 15, boundary_costate: 4}
  target_refresh_steps: 10
  pretrain_steps: 1000
data:
  collocation_points: 1024
  terminal_points: 32
  time_window: {start_step: 1000, growth_steps: 6000}
