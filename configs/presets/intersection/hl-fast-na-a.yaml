# HL, Case 1 (na, a): intersection/hl-fast (the fast schedule for a 2-core CPU) with this type
# configuration's types, output scale and loss normalisers, as intersection/hl-reference-na-a sets them.
extends: intersection/hl-fast
description: HL, intersection (na, a), fast schedule for a 2-core CPU
game: {params: {types: [na, a]}}
network: {output_scale: 0.1}
method: {normalisers: {value: 40, costate: 120, boundary: 5, hji: 200}}
