# Hybrid learning, Case 1 (a,a), tuned for issue 3's budget: ground truth + training within 20 minutes on a
# 2-core CPU, value MAE <= 3.5 and <= 1% avoidable collisions on 600 X_GT test starts (docs/learning.md, "The
# fast preset"). The reference's losses, normalisers, boundary norm, output scale and phase structure (SL,
# then SL + HJI terms with an expanding time window), with three changes: minibatches of 1 024 ground-truth
# and 1 024 collocation points (32 at t = T, the reference's 3 %) instead of the full batch, a cosine
# learning-rate decay 1e-3 -> 1e-5 instead of the constant 2e-5, and 90 000 + 30 000 steps instead of
# 100 000 + 100 000. One CPU thread is robust on a shared machine; on an idle one
# `--set trainer.cpu_threads=2` is 1.2x faster. intersection/hl-quick is the same at a tenth of the steps.
extends: intersection/hl-reference
description: HL, intersection (a,a), fast schedule for a 2-core CPU (20-minute budget)
method:
  supervised_steps: 90000
data:
  supervised_batch: 1024
  collocation_points: 1024
  terminal_points: 32
  time_window: {start_step: 90000, growth_steps: 15000}
optimiser:
  learning_rate: {kind: cosine, start: 1.0e-3, end: 1.0e-5, steps: 120000}
trainer:
  max_steps: 120000
  validate_every_steps: 5000
  checkpoint_every_steps: 5000
  cpu_threads: 1
