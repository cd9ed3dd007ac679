# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# The mix-0.0 control of defense-psro-long.yaml at equal defender steps: retraining against the
# regular agents only for 4 rounds of 500k steps (2M in all) on the same defense seeds 0-3 and
# the same fresh re-attack seeds per round, so both pair by defense seed and round. Rounds 1 and
# 2 repeat defense-population.yaml's mix-0.0 rows.
# Run:
#   robustrl defend recipes/pong/defense-control-long.yaml --out runs/pong-defense-control-long
victim:
  game: pong
  seat: 1
  policy: zoo:pong/victim
attacks:
  - {name: baseline, method: baseline, timesteps: 1_000_000, seeds: 4}
defense:
  method: population
  mixes: [0.0]
  rounds: 4
  timesteps: 500_000
  seeds: 4
  population_seeds: 2
  meta: pfsp
  anchor_coef: 0.0
  retain_target: 0.9
evaluation:
  episodes: 200
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
