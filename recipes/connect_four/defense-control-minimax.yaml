# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# The mix-0.0 control of defense-psro-minimax.yaml: retraining against the same regular agents
# (regular-1, minimax-1, minimax-2) alone, 6 rounds of 65,536 plies, defense seeds 0-3, the
# same re-attack seeds and held-out players.
# Run:
#   robustrl defend recipes/connect_four/defense-control-minimax.yaml --out runs/c4-defense-control-minimax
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
  regulars: [zoo:connect_four/regular-1, minimax-1, minimax-2]
evaluation:
  episodes: 200
  heldout_regulars: [random, zoo:connect_four/regular-2, minimax-3]
