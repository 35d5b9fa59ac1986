# HL, Case 1 (na, na): intersection/hl-fast (the fast schedule for a 2-core CPU) with this type
# configuration's types, output scale and loss normalisers, as intersection/hl-reference-na-na sets them.
extends: intersection/hl-fast
description: HL, intersection (na, na), fast schedule for a 2-core CPU
game: {params: {types: [na, na]}}
network: {output_scale: 0.1}
method: {normalisers: {value: 80, costate: 120, boundary: 2.5, hji: 200}}
