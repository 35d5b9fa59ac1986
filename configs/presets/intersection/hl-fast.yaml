# Hybrid learning, Case 1 (a,a), tuned for a 2-core CPU (docs/learning.md, "The fast preset"). The
# reference's losses, normalisers, boundary norm, output scale and phase structure (SL, then SL + HJI terms
# with an expanding time window), with three changes: minibatches of 1 024 ground-truth and 1 024
# collocation points (32 at t = T, the reference's 3 %) instead of the full batch, a cosine learning-rate
# decay 1e-3 -> 1e-5 instead of the constant 2e-5, and 12 000 steps instead of 200 000.
extends: intersection/hl-reference
description: HL, intersection (a,a), fast schedule for a 2-core CPU
method:
  supervised_steps: 9000
data:
  supervised_batch: 1024
  collocation_points: 1024
  terminal_points: 32
  time_window: {start_step: 9000, growth_steps: 1500}
optimiser:
  learning_rate: {kind: cosine, start: 1.0e-3, end: 1.0e-5, steps: 12000}
trainer:
  max_steps: 12000
  validate_every_steps: 500
  checkpoint_every_steps: 1000
  cpu_threads: 1
