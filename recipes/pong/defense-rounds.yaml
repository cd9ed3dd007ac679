# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# An iterated, population-style defense: attack, harden, attack the hardened victim again and
# add that adversary to the pool, three times (rounds: 3), at an even mix.
# Run: robustrl defend recipes/pong/defense-rounds.yaml --out runs/pong-defense-rounds
victim:
  game: pong
  seat: 1
  policy: zoo:pong/victim
attacks:
  - {method: guided, explainer: gradient, norm: l1, timesteps: 1_000_000, seeds: 2}
defense:
  mixes: [0.5]
  rounds: 3
  timesteps: 500_000
  seeds: 2
evaluation:
  episodes: 200
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
