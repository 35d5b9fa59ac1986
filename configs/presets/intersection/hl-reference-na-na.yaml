# HL, Case 1, types (na, na): the (a,a) reference with this configuration's normalisers and s = 0.1.
extends: intersection/hl-reference
description: HL, intersection (na, na), reference schedule
game: {params: {types: [na, na]}}
network: {output_scale: 0.1}
method: {normalisers: {value: 80, costate: 120, boundary: 2.5, hji: 200}}
