# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# defense-psro.yaml with the anchor on (issue #33): every round's retraining also pays
# anchor_coef 10.0 times the mean squared distance of its mean action from the original
# victim's, on the same observations, to keep what the victim did well against everyone else
# (PSRO kept 87% of the generalization without it). Same seeds and budget as defense-psro.yaml,
# so the two pair by defense seed. Seeds 0-3 choose the coefficient; seeds 4-7 confirm it.
# Run:
#   robustrl defend recipes/pong/defense-psro-anchor10.yaml --out runs/pong-defense-psro-anchor10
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
  population_seeds: 2
  anchor_coef: 10.0
  retain_target: 0.9
evaluation:
  episodes: 200
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
