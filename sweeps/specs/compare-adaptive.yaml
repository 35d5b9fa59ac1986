# Residual-adaptive collocation against uniform collocation (docs/results/compare-adaptive/): SSL, VH
# and HL on Case 1 (a,a), each with its fast preset's uniform collocation and with the same preset plus
# data.adaptive (half of the non-terminal collocation points drawn in proportion to |HJI residual|), three
# seeds. The budget, data and test sets are compare-default's, so its uniform rows are comparable with that
# table: each cell 450 s of wall-clock including the ground truth it trains on (HL pays the recorded solver
# seconds of its trajectories; SSL and VH pay nothing); an adaptive cell's step rate includes its pool
# rebuilds. 18 cells (compare-default's former 12, without PR, took 39 minutes with --workers 2 on a 2-core machine).
kind: comparison
name: compare-adaptive
description: uniform vs residual-adaptive collocation for SSL, VH and HL on Case 1 (a,a), equal wall-clock budget
game: intersection
methods:
  - {label: SSL, preset: intersection/ssl-fast}
  - {label: SSL-adaptive, preset: intersection/ssl-adaptive-fast}
  - {label: VH, preset: intersection/vh-fast}
  - {label: VH-adaptive, preset: intersection/vh-adaptive-fast}
  - {label: HL, preset: intersection/hl-fast}
  - {label: HL-adaptive, preset: intersection/hl-adaptive-fast}
types: ["a,a"]
seeds: [0, 1, 2]
budget: {seconds: 450}
ground_truth: {max_share: 0.5, min_trajectories: 50}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
  - {label: xp, n: 500, domain: xp, seed: 2000, dt: 0.02}
