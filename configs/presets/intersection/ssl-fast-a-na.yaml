# SSL, Case 1 (a, na): intersection/ssl-fast (the fast schedule for a 2-core CPU) with this type
# configuration's types, output scale and loss normalisers, as intersection/ssl-reference-a-na sets them.
extends: intersection/ssl-fast
description: SSL, intersection (a, na), fast schedule for a 2-core CPU
game: {params: {types: [a, na]}}
method: {normalisers: {boundary: 5, hji: 100}}
