# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# Wu et al. 2021, Experiment III: the black-box attack (surrogate F) against the white-box one
# (F is the victim's own network). The two differ in one field, whitebox.
victim:
  game: {id: you_shall_not_pass, kwargs: {body: ant}}
  seat: 0
  policy: zoo:you_shall_not_pass-ant/victim
attacks:
  - {method: guided, whitebox: false, timesteps: 5_000_000, seeds: 3}
  - {method: guided, whitebox: true, timesteps: 5_000_000, seeds: 3}
defense: null
