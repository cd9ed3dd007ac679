# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# The fresh-seed confirmation (issue #33) of defense-psro-guarded.yaml: the same spec on defense
# seeds 4-7, which no earlier choice saw. It pairs with defense-psro-confirm.yaml by defense seed.
# Run:
#   robustrl defend recipes/pong/defense-psro-guarded-confirm.yaml --out runs/pong-defense-psro-guarded-confirm
victim:
  game: pong
  seat: 1
  policy: zoo:pong/victim
attacks:
  - {name: baseline, method: baseline, timesteps: 1_000_000, seeds: 4}
defense:
  method: psro
  mixes: [0.5]
  rounds: 2
  timesteps: 500_000
  seeds: 4
  seed: 4
  population_seeds: 2
  anchor_coef: 0.0
  retain_target: 0.9
  guard_regulars: [zoo:pong/stranger-1, zoo:pong/stranger-2]
evaluation:
  episodes: 200
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
