# Supervised learning, Case 1 (a,a), with the changes of intersection/hl-fast: minibatches of 1 024
# ground-truth points, cosine learning rate 1e-3 -> 1e-5, 12 000 steps, one CPU thread.
extends: intersection/sl-reference
description: SL, intersection (a,a), fast schedule for a 2-core CPU
data:
  supervised_batch: 1024
optimiser:
  learning_rate: {kind: cosine, start: 1.0e-3, end: 1.0e-5, steps: 12000}
trainer:
  max_steps: 12000
  validate_every_steps: 500
  checkpoint_every_steps: 1000
  cpu_threads: 1
