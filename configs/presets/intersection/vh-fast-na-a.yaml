# VH, Case 1 (na, a): intersection/vh-fast (the fast schedule for a 2-core CPU) with this type
# configuration's types, output scale and loss normalisers, as intersection/vh-reference-na-a sets them.
extends: intersection/vh-fast
description: VH, intersection (na, a), fast schedule for a 2-core CPU
game: {params: {types: [na, a]}}
method: {normalisers: {boundary: 5, hji: 100}}
