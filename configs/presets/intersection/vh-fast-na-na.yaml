# VH, Case 1 (na, na): intersection/vh-fast (the fast schedule for a 2-core CPU) with this type
# configuration's types, output scale and loss normalisers, as intersection/vh-reference-na-na sets them.
extends: intersection/vh-fast
description: VH, intersection (na, na), fast schedule for a 2-core CPU
game: {params: {types: [na, na]}}
method: {normalisers: {boundary: 2.5, hji: 200}}
