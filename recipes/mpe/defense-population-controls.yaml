# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# The controls of defense-population.yaml on MPE simple_push (issue #16): the single-round mix
# defense (method ppo), 200k retraining steps, mixes 0.0 (regulars only) and 0.5, same attack,
# seeds and evaluation. A copy of the population run's directory reuses its attack stage.
# Run: robustrl defend recipes/mpe/defense-population-controls.yaml --out runs/mpe-defense-controls
victim:
  game:
    id: mpe2.simple_push_v3:parallel_env
    trust: true
    kwargs: {continuous_actions: true}
    obs_slices: [{opponent: [6, 8]}, {opponent: [17, 19]}]
  seat: 1
  policy: zoo:mpe-simple_push/victim
attacks:
  - {name: baseline, method: baseline, timesteps: 200_000, seeds: 2}
defense:
  method: ppo
  mixes: [0.0, 0.5]
  timesteps: 200_000
  seeds: 2
  regulars: [zoo:mpe-simple_push/regular-1]
evaluation:
  episodes: 200
  heldout_regulars: [random, passive]
