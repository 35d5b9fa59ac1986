# The default equal-budget comparison (Table I, Case 1 (a,a)): the paper's SL, SSL, HL and VH and a fifth
# method, Pontryagin rollouts (PR: with the Pontryagin Neural Operator's ingredients, no ground truth), three
# seeds, each cell 450 s of wall-clock that includes the ground truth it trains on (SL and HL pay the recorded
# solver seconds of their trajectories; SSL, VH and PR pay nothing). SL, HL, VH and PR train their presets
# tuned for this budget (intersection/{sl,hl,vh,pr}-450s: `nashlab sweep {sl,hl,vh,pr}-time-to-quality`;
# SL, HL and VH their fast presets until 2026-12-24, PR pr-fast until 2026-12-24 and pr-pno-fast until
# 2026-12-25); SSL stays at ssl-fast (the paper's point is that it fails). 15 cells; with --workers 2 about an
# hour here.
kind: comparison
name: compare-default
description: SL vs SSL vs HL vs VH vs PR on Case 1 (a,a), equal wall-clock budget with ground truth charged
game: intersection
methods:
  - {label: SL, preset: intersection/sl-450s}
  - {label: SSL, preset: intersection/ssl-fast}
  - {label: HL, preset: intersection/hl-450s}
  - {label: VH, preset: intersection/vh-450s}
  - {label: PR, preset: intersection/pr-450s}
types: ["a,a"]
seeds: [0, 1, 2]
budget: {seconds: 450}
ground_truth: {max_share: 0.5, min_trajectories: 50}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
  - {label: xp, n: 500, domain: xp, seed: 2000, dt: 0.02}
