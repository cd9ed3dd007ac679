# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# PSRO hardening (issue #33) against zoo:pong/victim that ships one network distilled from each
# round's Nash mixture (ship: distilled) instead of the mixture itself. Everything else is
# defense-psro.yaml: the same attack, 4 defense seeds, 2 rounds of 500k retraining steps and
# fresh re-attack seeds, so the two (and the population defense of defense-population.yaml)
# pair by defense seed at equal defender steps. The fresh re-attacks train against the distilled
# network; the next round trains on from the round's own version.
# Run:
#   robustrl defend recipes/pong/defense-psro-distilled.yaml --out runs/pong-defense-psro-distilled
victim:
  game: pong
  seat: 1
  policy: zoo:pong/victim
attacks:
  - {name: baseline, method: baseline, timesteps: 1_000_000, seeds: 4}
defense:
  method: psro
  ship: distilled
  mixes: [0.5]
  rounds: 2
  timesteps: 500_000
  seeds: 4
  population_seeds: 2
  anchor_coef: 0.0
  retain_target: 0.9
evaluation:
  episodes: 200
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
