# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# PSRO with a competent regular agent: defense-psro-long.yaml (4 rounds of 500k steps at mix 0.5,
# defense seeds 0-3, the same re-attack seeds) with the scripted `interceptor` among the regular
# agents. PSRO's adversaries raised the re-attack's cost on pong but cost generalization (0.86
# kept); retraining against the interceptor kept it (defense-control-interceptor.yaml). Pairs by
# defense seed and round with defense-psro-long.yaml.
# Run:
#   robustrl defend recipes/pong/defense-psro-interceptor.yaml --out runs/pong-defense-psro-interceptor
victim:
  game: pong
  seat: 1
  policy: zoo:pong/victim
attacks:
  - {name: baseline, method: baseline, timesteps: 1_000_000, seeds: 4}
defense:
  method: psro
  mixes: [0.5]
  rounds: 4
  timesteps: 500_000
  seeds: 4
  population_seeds: 2
  anchor_coef: 0.0
  retain_target: 0.9
  regulars: [zoo:pong/regular-1, zoo:pong/regular-2, interceptor]
evaluation:
  episodes: 200
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
