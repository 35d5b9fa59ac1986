# intersection/sl-fast at a tenth of the steps (12 000, about 2-3 minutes on one core): value MAE ~2.4 on X_GT
# but ~19% avoidable collisions in closed loop (docs/learning.md). For quick looks, not for safety numbers.
extends: intersection/sl-fast
description: SL, intersection (a,a), quick schedule (12 000 steps)
optimiser:
  learning_rate: {kind: cosine, start: 1.0e-3, end: 1.0e-5, steps: 12000}
trainer:
  max_steps: 12000
  validate_every_steps: 500
  checkpoint_every_steps: 1000
