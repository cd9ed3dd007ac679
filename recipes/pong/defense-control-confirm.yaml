# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# The fresh-seed confirmation (issue #33) of the mix-0.0 control in defense-population.yaml:
# retraining against the regular agents only, on defense seeds 4-7, at the same defender steps
# as defense-psro-confirm.yaml and defense-population-confirm.yaml, so all pair by defense seed.
# Run:
#   robustrl defend recipes/pong/defense-control-confirm.yaml --out runs/pong-defense-control-confirm
victim:
  game: pong
  seat: 1
  policy: zoo:pong/victim
attacks:
  - {name: baseline, method: baseline, timesteps: 1_000_000, seeds: 4}
defense:
  method: population
  mixes: [0.0]
  rounds: 2
  timesteps: 500_000
  seeds: 4
  seed: 4
  population_seeds: 2
  meta: pfsp
  anchor_coef: 0.0
  retain_target: 0.9
evaluation:
  episodes: 200
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
