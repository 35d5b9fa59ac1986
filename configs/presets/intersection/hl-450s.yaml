# Hybrid learning, Case 1 (a,a), for the default comparison's budget: 450 s of wall-clock with the ground truth
# charged (`nashlab compare compare-default`). intersection/hl-fast with half the steps supervised instead of
# three quarters, a deeper network (5 hidden layers of 64, GELU), minibatches of 128 ground-truth and 128
# collocation points (32 of them at t = T) instead of 1 024 each, and a cosine learning rate from 1.2e-3. Three
# studies found it, each on three seeds scored on the worst: `nashlab sweep hl-time-to-quality` (the phase
# split, the depth, batches of 256, a peak of 3e-4), `hl-450s-neighbours` (one change at a time: a peak of 6e-4
# or batches of 128) and `hl-450s-rate-and-batches` (the two crossed, and a peak of 1.2e-3); docs/results/ holds
# each. Smaller batches buy about 1.5x as many steps in the budget; the budget rescales the 120 000 steps below
# to what it buys, keeping the phases in proportion.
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
