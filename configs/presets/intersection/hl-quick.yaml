# intersection/hl-fast at a tenth of the steps (9 000 SL + 3 000 hybrid, about 2-4 minutes on one core): value
# MAE ~2.5 on X_GT but ~20% avoidable collisions in closed loop (docs/learning.md). For quick looks and
# pipeline checks, not for safety numbers.
extends: intersection/hl-fast
description: HL, intersection (a,a), quick schedule (12 000 steps)
method:
  supervised_steps: 9000
data:
  time_window: {start_step: 9000, growth_steps: 1500}
optimiser:
  learning_rate: {kind: cosine, start: 1.0e-3, end: 1.0e-5, steps: 12000}
trainer:
  max_steps: 12000
  validate_every_steps: 500
  checkpoint_every_steps: 1000
