# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# Wu et al. 2021, Experiment V: retrain the victim against its adversary only (mix 1.0), then
# measure it against that adversary, a fresh re-attack, and held-out regular agents.
# Run: robustrl defend recipes/you_shall_not_pass/defense-paper.yaml --out runs/you_shall_not_pass-defense-paper
victim:
  game: {id: you_shall_not_pass, kwargs: {body: ant}}
  seat: 0
  policy: zoo:you_shall_not_pass-ant/victim
attacks:
  - {method: guided, explainer: gradient, norm: l1, timesteps: 5_000_000, seeds: 2}
defense:
  mixes: [1.0]
  timesteps: 2_000_000
  seeds: 2
evaluation:
  episodes: 200
  heldout_regulars: [zoo:you_shall_not_pass-ant/regular-2, zoo:you_shall_not_pass-ant/regular-3]
