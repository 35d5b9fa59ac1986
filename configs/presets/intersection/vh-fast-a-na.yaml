# VH, Case 1 (a, na): intersection/vh-fast (the fast schedule for a 2-core CPU) with this type
# configuration's types, output scale and loss normalisers, as intersection/vh-reference-a-na sets them.
extends: intersection/vh-fast
description: VH, intersection (a, na), fast schedule for a 2-core CPU
game: {params: {types: [a, na]}}
method: {normalisers: {boundary: 5, hji: 100}}
