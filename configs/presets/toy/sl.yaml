# The paper's 1-D toy (docs/reference-protocol.md#toy), supervised: the two points (-0.75, -1) and (0.25, 0) with gradient target 0,
# sum|V - V*| + sum|V'|; 1 000 steps, 1-4-4-1 tanh, lr 2e-3. Expected: the jump is recovered.
description: toy, SL
game: {name: toy, params: {a: 1.0e-7}}
network: {width: 4, depth: 2, activation: tanh, output_scale: 1.0}
method:
  name: supervised
  normalisers: {value: 1, costate: 1}
data: {collocation_points: 0, validation_collocation_points: 256}
optimiser: {learning_rate: 2.0e-3}
trainer: {max_steps: 1000, validate_every_steps: 500, checkpoint_every_steps: 1000, log_every_steps: 50}
