# The ablation of Pontryagin rollouts' further ingredients (issue: PR at the hybrid method's level), Case 1 (a,a),
# three seeds, at the default comparison's equal wall-clock budget (450 s a cell; PR pays no ground truth), tested
# on the same 600 X_GT and 500 X_XP starts:
#   - PR: PR as it was (intersection/pr-fast);
#   - PR-all: every ingredient of the Pontryagin Neural Operator on: intersection/pr-pno-fast with its rollout
#     starts re-drawn by their HJI residual (the preset leaves that off since this ablation);
#   - PR-all with each ingredient turned off in turn (PR-all-uniform, without the re-drawing, is the preset);
#   - PR-all with each of the two the preset leaves off turned on: a separate costate head, learnable slopes.
# "no pre-training" also starts the HJI time window at once (the window's first steps stay boundary-only, SSL's way).
# 10 methods x 3 seeds = 30 cells: about 3.8 hours with one worker here, 1.9 with two; rerunning resumes (methods
# added at the end train only their own cells).
kind: comparison
name: pr-ingredients
description: PR's ingredients on and off (HJI terms, terminal pre-training, residual re-drawn starts and their domain, fitted targets, costate weight, costate head, learnable slopes), Case 1 (a,a)
game: intersection
methods:
  - {label: PR, preset: intersection/pr-fast}
  - {label: PR-all, preset: intersection/pr-pno-fast, overrides: {method.residual_resample: true}}
  - {label: PR-all-no-hji, preset: intersection/pr-pno-fast,
     overrides: {method.residual_resample: true, method.normalisers.hji: null}}
  - {label: PR-all-no-pretrain, preset: intersection/pr-pno-fast,
     overrides: {method.residual_resample: true, method.pretrain_steps: 0, method.normalisers.boundary_costate: null,
                 data.time_window: {start_step: 0, growth_steps: 6000}}}
  - {label: PR-all-hj-starts, preset: intersection/pr-pno-fast,
     overrides: {method.residual_resample: true, method.start_domain: hj}}
  - {label: PR-all-uniform, preset: intersection/pr-pno-fast}
  - {label: PR-all-every-step, preset: intersection/pr-pno-fast,
     overrides: {method.residual_resample: true, method.target_refresh_steps: 1}}
  - {label: PR-all-costate-120, preset: intersection/pr-pno-fast,
     overrides: {method.residual_resample: true, method.normalisers.costate_rollout: 120}}
  - {label: PR-all+head, preset: intersection/pr-pno-fast,
     overrides: {method.residual_resample: true, method.costate_head: true, method.normalisers.costate_consistency: 4}}
  - {label: PR-all+slope, preset: intersection/pr-pno-fast,
     overrides: {method.residual_resample: true, network.slope_scale: 10}}
types: ["a,a"]
seeds: [0, 1, 2]
budget: {seconds: 450}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
  - {label: xp, n: 500, domain: xp, seed: 2000, dt: 0.02}
