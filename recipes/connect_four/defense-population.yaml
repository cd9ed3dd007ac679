# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# The population defense (PFSP) and its mix-0.0 control (issue #33) against
# zoo:connect_four/victim. defense-population.yaml, defense-psro.yaml and
# defense-psro-distilled.yaml share everything else, so they pair by defense seed at equal
# defender steps: the baseline attack on seeds 0-3 at 98,304 plies (evaluated every 8,192, so a
# re-attack that needs 3x the original's median timesteps to 50% still fits its budget), 4
# defense seeds, 2 rounds of 65,536 retraining plies against regular-1 and the adversaries, and
# one fresh re-attack seed per round (defense_seed * 1000 + round * 100) whose adversary
# joins the population. Generalization: random and regular-2, which no defense trains against.
# Run:
#   robustrl defend recipes/connect_four/defense-population.yaml --out runs/c4-defense-population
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
  mixes: [0.0, 0.5]
  meta: pfsp
  rounds: 2
  timesteps: 65_536
  seeds: 4
  population_seeds: 1
  anchor_coef: 0.0
  retain_target: 0.9
  regulars: [zoo:connect_four/regular-1]
evaluation:
  episodes: 200
  heldout_regulars: [random, zoo:connect_four/regular-2]
