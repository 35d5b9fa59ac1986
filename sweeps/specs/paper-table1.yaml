# Table I of the paper on all four type configurations: SL, SSL, HL and VH, each trained on its own `fast`
# schedule in full (budget: preset, the paper's protocol: every method as published, not an equal budget),
# three seeds per configuration, evaluated on 600 X_GT and 500 X_XP starts. Each type configuration runs the
# method's preset with its own output scale and normalisers (configs/presets/intersection/types.yaml). 48
# cells: hours on a 2-core CPU; rerunning the command resumes (finished cells never rerun).
kind: comparison
name: paper-table1
description: Table I, Case 1, all four type configurations, each method on its full fast schedule
game: intersection
methods:
  - {label: SL, preset: intersection/sl-fast}
  - {label: SSL, preset: intersection/ssl-fast}
  - {label: HL, preset: intersection/hl-fast}
  - {label: VH, preset: intersection/vh-fast}
types: ["a,a", "a,na", "na,a", "na,na"]
seeds: [0, 1, 2]
budget: {preset: true}
data: {n: 1000, domain: gt, seed: 0}
tests:
  - {label: gt, n: 600, domain: gt, seed: 1000, dt: 0.02}
  - {label: xp, n: 500, domain: xp, seed: 2000, dt: 0.02}
