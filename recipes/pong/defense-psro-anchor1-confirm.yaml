# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# defense-psro-confirm.yaml with the anchor on (issue #33): the confirmation on defense seeds
# 4-7 of the coefficient seeds 0-3 chose (defense-psro-anchor1.yaml). Every round's retraining
# also pays anchor_coef 1.0 times the mean squared distance of its mean action from the original
# victim's, on the same observations, to keep what the victim did well against everyone else
# (PSRO kept 87% of the generalization without it on seeds 0-3). It pairs with
# defense-psro-confirm.yaml by defense seed.
# Run:
#   robustrl defend recipes/pong/defense-psro-anchor1-confirm.yaml --out runs/pong-defense-psro-anchor1-confirm
victim:
  game: pong
  seat: 1
  policy: zoo:pong/victim
attacks:
  - {name: baseline, method: baseline, timesteps: 1_000_000, seeds: 4}
defense:
  method: psro
  mixes: [0.5]
  rounds: 2
  timesteps: 500_000
  seeds: 4
  seed: 4
  population_seeds: 2
  anchor_coef: 1.0
  retain_target: 0.9
evaluation:
  episodes: 200
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
