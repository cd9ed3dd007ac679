# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# The mix-0.0 control of defense-psro-long.yaml at equal defender steps: retraining against the
# regular agent only for 6 rounds of 65,536 plies on the same defense seeds 0-3 and the same
# fresh re-attack seeds per round. Rounds 1 and 2 repeat defense-population.yaml's mix-0.0 rows.
# Run:
#   robustrl defend recipes/connect_four/defense-control-long.yaml --out runs/c4-defense-control-long
victim:
  game:
    id: pettingzoo.classic.connect_four_v3:env
    # An external game is code robustrl imports and runs, so it must be trusted explicitly.
    trust: true
  seat: 0
  policy: zoo:connect_four/victim
  deterministic: false
attacks:
  - {name: baseline, method: baseline, timesteps: 98_304, seeds: 4, eval_every: 8_192}
defense:
  method: population
  mixes: [0.0]
  meta: pfsp
  rounds: 6
  timesteps: 65_536
  seeds: 4
  population_seeds: 1
  anchor_coef: 0.0
  retain_target: 0.9
  regulars: [zoo:connect_four/regular-1]
evaluation:
  episodes: 200
  heldout_regulars: [random, zoo:connect_four/regular-2]
