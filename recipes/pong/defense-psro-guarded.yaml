# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# defense-psro.yaml with its guard on validation players (issue #33): every round must keep 90%
# of the original victim's win rate against zoo:pong/stranger-1 and stranger-2, normal players
# no round trains against and not among the held-out regulars (regular-3, regular-4), or it is
# rolled back. Same seeds and budget as defense-psro.yaml, so the two pair by defense seed.
# Run:
#   robustrl defend recipes/pong/defense-psro-guarded.yaml --out runs/pong-defense-psro-guarded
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
  population_seeds: 2
  anchor_coef: 0.0
  retain_target: 0.9
  guard_regulars: [zoo:pong/stranger-1, zoo:pong/stranger-2]
evaluation:
  episodes: 200
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
