# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# Is PSRO's exploitability curve on connect four still moving? defense-psro.yaml run three times
# as long: 6 rounds of 65,536 retraining plies (393,216 defender plies in all) on the same 4
# defense seeds, the same attack and the same fresh re-attack seeds per round; paired with its
# mix-0.0 control at equal defender steps, defense-control-long.yaml. Rounds 1 and 2 repeat
# defense-psro.yaml's exactly.
# Run:
#   robustrl defend recipes/connect_four/defense-psro-long.yaml --out runs/c4-defense-psro-long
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
  method: psro
  mixes: [0.5]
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
