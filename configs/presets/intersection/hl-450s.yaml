# Hybrid learning, Case 1 (a,a), for the default comparison's budget: 450 s of wall-clock with the ground truth
# charged (`nashlab compare compare-default`). The best of `nashlab sweep hl-time-to-quality` (each
# configuration on three seeds, scored on its worst; docs/results/hl-time-to-quality): intersection/hl-fast with
# half the steps supervised instead of three quarters, minibatches of 256 ground-truth and 256 collocation
# points (32 of them at t = T) instead of 1 024 each, a deeper network (5 hidden layers of 64, GELU) and a
# cosine learning rate from 3e-4 instead of 1e-3. That peak is 6e-4 since `nashlab sweep hl-450s-neighbours`
# (one change at a time around those settings, docs/results/hl-450s-neighbours). Smaller batches buy about
# 1.3x as many steps in the budget; the budget rescales the 120 000 steps below to what it buys, keeping the
# phases in proportion.
extends: intersection/hl-fast
description: HL, intersection (a,a), tuned for the default comparison's 450 s budget
network: {depth: 5, activation: gelu}
method:
  supervised_steps: 60000
data:
  supervised_batch: 128
  collocation_points: 128
  time_window: {start_step: 60000, growth_steps: 15000}
optimiser:
  learning_rate: {start: 1.2e-3}
