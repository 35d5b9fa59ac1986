# intersection/hl-fast with residual-adaptive collocation, as intersection/ssl-adaptive-fast: in the hybrid
# phase (from step 90 000) half of the 992 non-terminal collocation points (496) come from a 20 000-point
# pool drawn in proportion to |HJI residual|, rescored every 100 steps; the rest uniform, the 32 terminal
# points and the ground-truth batches unchanged. The supervised phase is hl-fast's exactly.
extends: intersection/hl-fast
description: HL, intersection (a,a), fast schedule, residual-adaptive collocation
data:
  adaptive: {share: 0.5, pool_points: 20000, refresh_steps: 100, power: 1.0}
