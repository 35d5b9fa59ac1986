# SL, Case 1 (na, na): intersection/sl-fast (the fast schedule for a 2-core CPU) with this type
# configuration's types, output scale and loss normalisers, as intersection/sl-reference-na-na sets them.
extends: intersection/sl-fast
description: SL, intersection (na, na), fast schedule for a 2-core CPU
game: {params: {types: [na, na]}}
network: {output_scale: 0.1}
method: {normalisers: {value: 80, costate: 120}}
