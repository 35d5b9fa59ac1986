# Case 1's type configurations: what `types` (`nashlab train PRESET --types a,na`, a spec's `types`) sets in
# an intersection preset. Besides game.params.types, each configuration's section holds, per method
# (method.name), the output scale s and loss normalisers the reference uses for it
# (docs/reference-protocol.md#normalisation, #supervised, #self-supervised, #hybrid; VH takes SSL's). They are
# merged over the preset as an `extends` child is (mappings key by key): everything else, the schedule
# included, stays the preset's. A method without a section (pontryagin) changes only the types. The (a,a)
# sections are what the presets themselves hold (tested), so `--types a,a` changes nothing.
"a,a":
  supervised: {network: {output_scale: 1.0}, method: {normalisers: {value: 40, costate: 120}}}
  hybrid: {network: {output_scale: 1.0}, method: {normalisers: {value: 40, costate: 120, boundary: 15, hji: 200}}}
  self_supervised: {network: {output_scale: 0.1}, method: {normalisers: {boundary: 10, hji: 200}}}
  value_hardening: {network: {output_scale: 0.1}, method: {normalisers: {boundary: 10, hji: 200}}}
"a,na": &mixed  # (na,a) below is the same
  supervised: {network: {output_scale: 0.1}, method: {normalisers: {value: 40, costate: 120}}}
  hybrid: {network: {output_scale: 0.1}, method: {normalisers: {value: 40, costate: 120, boundary: 5, hji: 200}}}
  self_supervised: {network: {output_scale: 0.1}, method: {normalisers: {boundary: 5, hji: 100}}}
  value_hardening: {network: {output_scale: 0.1}, method: {normalisers: {boundary: 5, hji: 100}}}
"na,a": *mixed
"na,na":
  supervised: {network: {output_scale: 0.1}, method: {normalisers: {value: 80, costate: 120}}}
  hybrid: {network: {output_scale: 0.1}, method: {normalisers: {value: 80, costate: 120, boundary: 2.5, hji: 200}}}
  self_supervised: {network: {output_scale: 0.1}, method: {normalisers: {boundary: 2.5, hji: 200}}}
  value_hardening: {network: {output_scale: 0.1}, method: {normalisers: {boundary: 2.5, hji: 200}}}
