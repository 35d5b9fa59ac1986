# SL, Case 1 (a, na): intersection/sl-fast (the fast schedule for a 2-core CPU) with this type
# configuration's types, output scale and loss normalisers, as intersection/sl-reference-a-na sets them.
extends: intersection/sl-fast
description: SL, intersection (a, na), fast schedule for a 2-core CPU
game: {params: {types: [a, na]}}
network: {output_scale: 0.1}
method: {normalisers: {value: 40, costate: 120}}
