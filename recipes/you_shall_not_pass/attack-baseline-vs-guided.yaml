# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# Wu et al. 2021, Experiment IV: the plain PPO adversary against the explainability-guided one,
# same budget and seeds. Run: robustrl attack recipes/you_shall_not_pass/attack-baseline-vs-guided.yaml
victim:
  game: {id: you_shall_not_pass, kwargs: {body: ant}}
  seat: 0
  policy: zoo:you_shall_not_pass-ant/victim
attacks:
  - {method: baseline, timesteps: 5_000_000, seeds: 3}
  - {method: guided, explainer: gradient, norm: l1, timesteps: 5_000_000, seeds: 3}
defense: null
