# Pontryagin rollouts against the paper's four methods (Table I, Case 1 (a,a)), equal wall-clock budget: the
# default comparison's cells plus PR (intersection/pr-fast), which trains on no ground truth and so pays
# none; SL and HL pay the recorded solver seconds of their trajectories. 15 cells, three seeds.
kind: comparison
name: compare-pr
description: PR vs SL, SSL, HL and VH on Case 1 (a,a), equal wall-clock budget with ground truth charged
game: intersection
methods:
  - {label: SL, preset: intersection/sl-fast}
  - {label: SSL, preset: intersection/ssl-fast}
  - {label: HL, preset: intersection/hl-fast}
  - {label: VH, preset: intersection/vh-fast}
  - {label: PR, preset: intersection/pr-fast}
types: ["a,a"]
seeds: [0, 1, 2]
budget: {seconds: 450}
ground_truth: {max_share: 0.5, min_trajectories: 50}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
  - {label: xp, n: 500, domain: xp, seed: 2000, dt: 0.02}
