# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# Does retraining against a competent player harden the pong victim? defense-control-long.yaml
# (mix 0.0: regular agents only, 4 rounds of 500k steps, defense seeds 0-3, the same re-attack
# seeds) with the scripted `interceptor` among the regular agents. The interceptor reads the
# ball's velocity, meets the ball where it will cross its line and returns it steeply away from
# the victim's paddle; it beats the shipped victim in 94% of rounds. The pairs by defense seed
# and round with defense-control-long.yaml say what a competent regular adds; tic-tac-toe's
# perfect player cut the exact worst case from 0.92 to 0.13-0.15.
# Run:
#   robustrl defend recipes/pong/defense-control-interceptor.yaml --out runs/pong-defense-control-interceptor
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
  regulars: [zoo:pong/regular-1, zoo:pong/regular-2, interceptor]
evaluation:
  episodes: 200
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
