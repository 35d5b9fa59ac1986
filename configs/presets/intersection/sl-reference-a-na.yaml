# SL, Case 1, types (a, na): the (a,a) reference with this configuration's normalisers and s = 0.1.
extends: intersection/sl-reference
description: SL, intersection (a, na), reference schedule
game: {params: {types: [a, na]}}
network: {output_scale: 0.1}
method: {normalisers: {value: 40, costate: 120}}
