# Supervised learning, Case 2, with the changes of intersection/sl-fast (minibatches of 1 024 ground-truth
# points, cosine learning rate 1e-3 -> 1e-5, 120 000 steps, one CPU thread). Not tuned on Case 2.
extends: narrow_road/sl-reference
description: SL, narrow road, fast schedule for a 2-core CPU
data:
  supervised_batch: 1024
optimiser:
  learning_rate: {kind: cosine, start: 1.0e-3, end: 1.0e-5, steps: 120000}
trainer:
  max_steps: 120000
  validate_every_steps: 5000
  checkpoint_every_steps: 5000
  cpu_threads: 1
