# intersection/ssl-fast with residual-adaptive collocation (docs/learning.md, "Residual-adaptive
# collocation"): half of the 2 015 non-terminal collocation points of each step (1 007) are drawn from a
# pool of 20 000 candidates, uniform in X_HJ x the time window when the pool is built, with probability
# proportional to the network's |HJI residual| there; the pool is rescored every 100 steps. The other
# 1 008 stay uniform, the 33 terminal points are unchanged. Everything else is ssl-fast's.
extends: intersection/ssl-fast
description: SSL, intersection (a,a), fast schedule, residual-adaptive collocation
data:
  adaptive: {share: 0.5, pool_points: 20000, refresh_steps: 100, power: 1.0}
