# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# Wu et al. 2021, Experiment I: how lambda(t) is chosen. Three explainers of the victim
# surrogate, and the two ablations: random importance and a constant lambda.
victim:
  game: {id: you_shall_not_pass, kwargs: {body: ant}}
  seat: 0
  policy: zoo:you_shall_not_pass-ant/victim
attacks:
  - {method: guided, explainer: gradient, timesteps: 5_000_000, seeds: 3}
  - {method: guided, explainer: integrated_gradients, ig_steps: 16, timesteps: 5_000_000, seeds: 3}
  - {method: guided, explainer: smoothgrad, smoothgrad_samples: 16, timesteps: 5_000_000, seeds: 3}
  - {method: guided, explainer: random, timesteps: 5_000_000, seeds: 3}
  - {method: guided, explainer: constant, lambda_constant: 0.5, timesteps: 5_000_000, seeds: 3}
defense: null
