# intersection/vh-fast with residual-adaptive collocation, as intersection/ssl-adaptive-fast: half of the
# non-terminal collocation points from a 20 000-point pool drawn in proportion to |HJI residual| (at the
# current hardening gamma), rescored every 100 steps; the rest uniform.
extends: intersection/vh-fast
description: VH, intersection (a,a), fast schedule, residual-adaptive collocation
data:
  adaptive: {share: 0.5, pool_points: 20000, refresh_steps: 100, power: 1.0}
