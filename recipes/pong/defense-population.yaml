# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# The population defense (issue #16): each round weighs the population of adversaries by PFSP
# against the current victim, hardens on that mixture, rolls the round back if the victim keeps
# less than retain_target of its held-in generalization, and re-attacks the hardened victim with
# two fresh seeds whose adversaries join the population. Mix 0.0 (regular agents only, the same
# steps) is the control every other mix is paired with, by seed; the report's Defense
# exploitability table puts the original victim beside them. Budgets are a starting point: no
# numbers measured with this recipe are in the README yet.
# Run: robustrl defend recipes/pong/defense-population.yaml --out runs/pong-defense-population
victim:
  game: pong
  seat: 1
  policy: zoo:pong/victim
attacks:
  - {method: guided, explainer: gradient, norm: l1, timesteps: 1_000_000, seeds: 4}
defense:
  method: population
  mixes: [0.0, 0.5]
  rounds: 3
  timesteps: 500_000
  seeds: 4
  population_seeds: 2
  meta: pfsp
  anchor_coef: 0.0
  retain_target: 0.9
evaluation:
  episodes: 200
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
