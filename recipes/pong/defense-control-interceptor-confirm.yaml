# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# The fresh-seed confirmation (issue #33) of defense-control-interceptor.yaml: the same 4 rounds
# of 500k retraining steps against regular-1, regular-2 and the scripted interceptor, on defense
# seeds 4-7, paired with defense-control-long-confirm.yaml (the same rounds without the
# interceptor).
# Run:
#   robustrl defend recipes/pong/defense-control-interceptor-confirm.yaml --out runs/pong-defense-control-interceptor-confirm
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
  seed: 4
  population_seeds: 2
  meta: pfsp
  anchor_coef: 0.0
  retain_target: 0.9
  regulars: [zoo:pong/regular-1, zoo:pong/regular-2, interceptor]
evaluation:
  episodes: 200
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
