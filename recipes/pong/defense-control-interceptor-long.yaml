# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# Is the curve still falling? defense-control-interceptor.yaml (mix 0.0, the scripted
# interceptor among the regulars, defense seeds 0-3) run to 8 rounds of 500k steps (4M defender
# steps). Rounds 1-4 are that run's own (the rounds are reused from defense/chains/ when this
# runs in a copy of its run directory); rounds 5-8 say whether more retraining against a
# player that out-plays the victim makes the fresh attacker pay more.
# Run:
#   robustrl defend recipes/pong/defense-control-interceptor-long.yaml --out runs/pong-defense-control-interceptor-long
victim:
  game: pong
  seat: 1
  policy: zoo:pong/victim
attacks:
  - {name: baseline, method: baseline, timesteps: 1_000_000, seeds: 4}
defense:
  method: population
  mixes: [0.0]
  rounds: 8
  timesteps: 500_000
  seeds: 4
  population_seeds: 2
  meta: pfsp
  anchor_coef: 0.0
  retain_target: 0.9
  regulars: [zoo:pong/regular-1, zoo:pong/regular-2, interceptor]
evaluation:
  episodes: 200
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
