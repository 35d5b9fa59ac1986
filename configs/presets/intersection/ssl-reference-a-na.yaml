# SSL, Case 1, types (a, na): the (a,a) reference with this configuration's normalisers (s = 0.1 for all).
extends: intersection/ssl-reference
description: SSL, intersection (a, na), reference schedule
game: {params: {types: [a, na]}}
method: {normalisers: {boundary: 5, hji: 100}}
