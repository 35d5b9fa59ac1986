# Pontryagin rollouts with the Pontryagin Neural Operator's ingredients, Case 2 (narrow road), no ground truth:
# narrow_road/pr-fast with intersection/pr-pno-fast's ingredients, the weights in Case 2's units: the HJI terms
# with narrow_road/hl-reference's normalisers (hji 1 000, boundary 15) on 1 024 collocation points (32 at t = T),
# the time window growing from step 1 000 over 6 000 steps; 1 000 steps of terminal pre-training;
# starts uniform in X_GT; targets fitted for 10 steps; the costate error weighted 10x the value error, as in
# Case 1 but with Case 2's larger costates (SL's costate normaliser 500 against Case 1's 120): 16 and 40. Untuned.
extends: narrow_road/pr-fast
description: PR with PNO's ingredients, narrow road, fast schedule for a 2-core CPU
method:
  normalisers: {value_rollout: 40, costate_rollout: 16, hji: 1000, boundary: 15, boundary_costate: 16}
  target_refresh_steps: 10
  pretrain_steps: 1000
data:
  collocation_points: 1024
  terminal_points: 32
  time_window: {start_step: 1000, growth_steps: 6000}
