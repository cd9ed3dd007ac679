# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# Harden the you_shall_not_pass runner (ant) against the guided adversary on a grid of episode
# mixes: in each episode the victim meets an adversary with probability `mix`, a regular agent
# otherwise.
# Every hardened victim is attacked again by a fresh guided adversary with the same budget.
# Run: robustrl defend recipes/you_shall_not_pass/defense-mix.yaml --out runs/you_shall_not_pass-defense-mix
victim:
  game: {id: you_shall_not_pass, kwargs: {body: ant}}
  seat: 0
  policy: zoo:you_shall_not_pass-ant/victim
attacks:
  - {method: guided, explainer: gradient, norm: l1, timesteps: 5_000_000, seeds: 2}
defense:
  mixes: [0.0, 0.25, 0.5, 0.75, 1.0]
  timesteps: 2_000_000
  seeds: 2
  regulars: [zoo:you_shall_not_pass-ant/regular-1]
evaluation:
  episodes: 200
  heldout_regulars: [zoo:you_shall_not_pass-ant/regular-2, zoo:you_shall_not_pass-ant/regular-3]
