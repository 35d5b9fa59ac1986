# Supervised learning, Case 1 (a,a), with the changes of intersection/hl-fast: minibatches of 1 024
# ground-truth points, cosine learning rate 1e-3 -> 1e-5, 120 000 steps (HL's step count), one CPU thread.
extends: intersection/sl-reference
description: SL, intersection (a,a), fast schedule for a 2-core CPU
data:
  supervised_batch: 1024
optimiser:
  learning_rate: {kind: cosine, start: 1.0e-3, end: 1.0e-5, steps: 120000}
trainer:
  max_steps: 120000
  validate_every_steps: 5000
  checkpoint_every_steps: 5000
  cpu_threads: 1
