# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# Is PSRO's exploitability curve still rising? defense-psro.yaml run twice as long: 4 rounds of
# 500k retraining steps (2M defender steps in all) on the same 4 defense seeds, the same attack
# and the same fresh re-attack seeds per round (defense_seed * 1000 + round * 100 + j). Rounds 1
# and 2 repeat defense-psro.yaml's exactly (training is reproducible bit for bit); rounds 3
# and 4 say whether the fresh attacker's cost keeps growing with the defender's compute.
# Run:
#   robustrl defend recipes/pong/defense-psro-long.yaml --out runs/pong-defense-psro-long
victim:
  game: pong
  seat: 1
  policy: zoo:pong/victim
attacks:
  - {name: baseline, method: baseline, timesteps: 1_000_000, seeds: 4}
defense:
  method: psro
  mixes: [0.5]
  rounds: 4
  timesteps: 500_000
  seeds: 4
  population_seeds: 2
  anchor_coef: 0.0
  retain_target: 0.9
evaluation:
  episodes: 200
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
