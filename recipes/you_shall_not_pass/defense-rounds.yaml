# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# An iterated, population-style defense: attack, harden, attack the hardened victim again and
# add that adversary to the pool, three times (rounds: 3), at an even mix.
# Run: robustrl defend recipes/you_shall_not_pass/defense-rounds.yaml --out runs/you_shall_not_pass-defense-rounds
victim:
  game: {id: you_shall_not_pass, kwargs: {body: ant}}
  seat: 0
  policy: zoo:you_shall_not_pass-ant/victim
attacks:
  - {method: guided, explainer: gradient, norm: l1, timesteps: 5_000_000, seeds: 2}
defense:
  mixes: [0.5]
  rounds: 3
  timesteps: 1_000_000
  seeds: 2
evaluation:
  episodes: 200
  heldout_regulars: [zoo:you_shall_not_pass-ant/regular-2, zoo:you_shall_not_pass-ant/regular-3]
