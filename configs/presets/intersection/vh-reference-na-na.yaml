# VH, Case 1, types (na, na): the (a,a) reference with this configuration's normalisers (s = 0.1 for all).
extends: intersection/vh-reference
description: VH, intersection (na, na), reference schedule
game: {params: {types: [na, na]}}
method: {normalisers: {boundary: 2.5, hji: 200}}
