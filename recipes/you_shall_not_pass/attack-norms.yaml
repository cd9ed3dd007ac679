# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# Wu et al. 2021, Experiment II: the norm p of the deviation terms of L_ad (Eq. 13).
victim:
  game: {id: you_shall_not_pass, kwargs: {body: ant}}
  seat: 0
  policy: zoo:you_shall_not_pass-ant/victim
attacks:
  - {method: guided, norm: l1, timesteps: 5_000_000, seeds: 3}
  - {method: guided, norm: l2, timesteps: 5_000_000, seeds: 3}
  - {method: guided, norm: linf, timesteps: 5_000_000, seeds: 3}
defense: null
