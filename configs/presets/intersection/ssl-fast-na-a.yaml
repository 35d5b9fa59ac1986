# SSL, Case 1 (na, a): intersection/ssl-fast (the fast schedule for a 2-core CPU) with this type
# configuration's types, output scale and loss normalisers, as intersection/ssl-reference-na-a sets them.
extends: intersection/ssl-fast
description: SSL, intersection (na, a), fast schedule for a 2-core CPU
game: {params: {types: [na, a]}}
method: {normalisers: {boundary: 5, hji: 100}}
