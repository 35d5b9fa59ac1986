# PR, Case 1 (na, a): intersection/pr-fast (Pontryagin rollouts, no ground truth) with only the types
# changed: the per-configuration model that the parametric intersection_types/pr-fast (the same network,
# normalisers and schedule) is measured against in bench/parametric.py, so the two differ only in being
# conditioned on the types or trained at fixed ones.
extends: intersection/pr-fast
description: PR, intersection (na, a), fast schedule for a 2-core CPU
game: {params: {types: [na, a]}}
