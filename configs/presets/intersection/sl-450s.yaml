# Supervised learning, Case 1 (a,a), for the default comparison's budget: 450 s of wall-clock with the ground
# truth charged (`nashlab compare compare-default`). The best of `nashlab sweep sl-time-to-quality` (each
# configuration on three seeds, scored on its worst; docs/results/sl-time-to-quality): intersection/sl-fast
# with minibatches of 512 ground-truth points instead of 1 024 and a wider network (4 hidden layers of 128,
# GELU) instead of 64 tanh; the cosine learning rate from 1e-3 is sl-fast's. A step costs about 2.5x sl-fast's
# on one thread (the width), so the budget buys about 20 000 of the 120 000 steps below, rescaled in proportion.
extends: intersection/sl-fast
description: SL, intersection (a,a), tuned for the default comparison's 450 s budget
network: {width: 128, activation: gelu}
data:
  supervised_batch: 512
