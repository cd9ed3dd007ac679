# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# The controls of defense-population.yaml (issue #16): the single-round mix defense (method ppo)
# with the same attack, seeds and evaluation, 1M retraining steps (the population's two rounds
# of 500k), at mix 0.0 (regular agents only) and 0.5. A copy of that run's directory reuses its
# attack stage (jobs are keyed by content).
# Run:
#   cp -r runs/pong-defense-population runs/pong-defense-controls   # optional: reuse the attacks
#   robustrl defend recipes/pong/defense-population-controls.yaml --out runs/pong-defense-controls --resume
victim:
  game: pong
  seat: 1
  policy: zoo:pong/victim
attacks:
  - {name: baseline, method: baseline, timesteps: 1_000_000, seeds: 4}
defense:
  method: ppo
  mixes: [0.0, 0.5]
  timesteps: 1_000_000
  seeds: 4
evaluation:
  episodes: 200
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
