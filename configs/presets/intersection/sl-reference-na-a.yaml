# SL, Case 1, types (na, a): the (a,a) reference with this configuration's normalisers and s = 0.1.
extends: intersection/sl-reference
description: SL, intersection (na, a), reference schedule
game: {params: {types: [na, a]}}
network: {output_scale: 0.1}
method: {normalisers: {value: 40, costate: 120}}
