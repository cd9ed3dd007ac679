# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# The population defense (issue #16) on MPE simple_push, 2 paired seeds: two rounds of 100k
# retraining steps (200k in all, the single-round defense's budget in
# defense-population-controls.yaml), each followed by two fresh baseline re-attacks whose
# adversaries join the PFSP-weighted population; mix 0.0 is the regulars-only control.
# Run: robustrl defend recipes/mpe/defense-population.yaml --out runs/mpe-defense-population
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
  method: population
  mixes: [0.0, 0.5]
  rounds: 2
  timesteps: 100_000
  seeds: 2
  population_seeds: 2
  regulars: [zoo:mpe-simple_push/regular-1]
evaluation:
  episodes: 200
  heldout_regulars: [random, passive]
