# VH, Case 1, types (na, a): the (a,a) reference with this configuration's normalisers (s = 0.1 for all).
extends: intersection/vh-reference
description: VH, intersection (na, a), reference schedule
game: {params: {types: [na, a]}}
method: {normalisers: {boundary: 5, hji: 100}}
