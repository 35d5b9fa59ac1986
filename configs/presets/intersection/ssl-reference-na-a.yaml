# SSL, Case 1, types (na, a): the (a,a) reference with this configuration's normalisers (s = 0.1 for all).
extends: intersection/ssl-reference
description: SSL, intersection (na, a), reference schedule
game: {params: {types: [na, a]}}
method: {normalisers: {boundary: 5, hji: 100}}
