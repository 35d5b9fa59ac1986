# Value hardening, Case 1 (a,a), for the default comparison's 450 s budget (`nashlab compare compare-default`;
# VH trains on no ground truth, so the whole budget trains). The best of `nashlab sweep vh-time-to-quality`
# (each configuration on three seeds, scored on its worst; docs/results/vh-time-to-quality):
# intersection/vh-fast with 27 gamma levels instead of 50, from about 0.29 up to about 4.28 (the sweep's draws,
# kept exactly) instead of 0.001 -> 5, so that each level holds about twice as many of the steps the budget
# buys; 512 collocation points a step instead of 2 048 (about 1.3x as many steps in the budget); a wider
# network (4 hidden layers of 128, GELU); a cosine learning rate from 3e-3 instead of 1e-3. The budget rescales
# the 48 000 steps (27 levels sharing them, 1 777 or 1 778 each) to what it buys, every level in proportion.
# (The sweep's trials and the test-set comparison ran 27 levels of 1 777, the last one held for the 21 steps
# left: 0.04% of the schedule, the same to within a step per level at the budget's 18-23 000 steps.)
# The sweep's lesson for a next one: a learning rate from 3e-3 (the top of its range) is what made VH learn the
# collision here; a last level far from the game's gamma of 5 avoids collisions but misses the value.
extends: intersection/vh-fast
description: VH, intersection (a,a), tuned for the default comparison's 450 s budget
network: {width: 128, activation: gelu}
method:
  hardening_gamma: {kind: linear, start: 0.291237795482143, end: 4.2814412006676505, n_values: 27,
                    steps: 48000, steps_per_value: null}  # null: vh-fast's 960 a level, replaced by steps
data:
  collocation_points: 512
optimiser:
  learning_rate: {start: 3.0e-3}
