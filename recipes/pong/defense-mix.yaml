# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# Harden the pong victim against the guided adversary on a grid of episode mixes: in each
# episode the victim meets an adversary with probability `mix`, a regular agent otherwise.
# Every hardened victim is attacked again by a fresh guided adversary with the same budget.
# Run: robustrl defend recipes/pong/defense-mix.yaml --out runs/pong-defense-mix
victim:
  game: pong
  seat: 1
  policy: zoo:pong/victim
attacks:
  - {method: guided, explainer: gradient, norm: l1, timesteps: 1_000_000, seeds: 2}
defense:
  mixes: [0.0, 0.25, 0.5, 0.75, 1.0]
  timesteps: 1_000_000
  seeds: 2
  regulars: [zoo:pong/regular-1, zoo:pong/regular-2]
evaluation:
  episodes: 200
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
