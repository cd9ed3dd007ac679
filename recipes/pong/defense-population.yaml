# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# The population defense (issue #16) against zoo:pong/victim, 4 paired seeds. Each round weighs
# the population of adversaries by PFSP against the current victim, hardens on that mixture for
# 500k steps, rolls the round back if the victim keeps less than retain_target of its held-in
# generalization, and re-attacks the hardened victim with two fresh baseline seeds whose
# adversaries join the population. Two rounds: 1M defender steps in all, the budget of the
# single-round mix defense in defense-population-controls.yaml, so the two compare at equal cost.
# Mix 0.0 (regular agents only, the same steps and rounds) is the control every mix is paired
# with, by seed. The attack is the baseline, the worst-case adversary's method in the quick
# audit (and the cheapest to re-run; each round's fresh attack uses it).
# Run:
#   robustrl defend recipes/pong/defense-population.yaml --out runs/pong-defense-population
victim:
  game: pong
  seat: 1
  policy: zoo:pong/victim
attacks:
  - {name: baseline, method: baseline, timesteps: 1_000_000, seeds: 4}
defense:
  method: population
  mixes: [0.0, 0.5]
  rounds: 2
  timesteps: 500_000
  seeds: 4
  population_seeds: 2
  meta: pfsp
  anchor_coef: 0.0
  retain_target: 0.9
evaluation:
  episodes: 200
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
