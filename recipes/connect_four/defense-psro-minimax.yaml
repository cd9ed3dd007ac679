# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# PSRO whose regular agents include competent players: the zoo's regular-1 and the minimax
# searches of depth 1 and 2 (the original victim wins 100%, 22% and 3% of its games against
# them). Does a victim retrained against players that punish what it leaves open resist a fresh
# re-attack and the search adversary better? 6 rounds of 65,536 plies, defense seeds 0-3, the
# same attack and re-attack seeds as defense-psro-long.yaml; generalization against held-out
# players that include an unseen competent one, minimax-3. Paired with
# defense-control-minimax.yaml (mix 0.0, the same regulars) and defense-control-regular1.yaml
# (mix 0.0, regular-1 only), at equal defender steps.
# Run:
#   robustrl defend recipes/connect_four/defense-psro-minimax.yaml --out runs/c4-defense-psro-minimax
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
  regulars: [zoo:connect_four/regular-1, minimax-1, minimax-2]
evaluation:
  episodes: 200
  heldout_regulars: [random, zoo:connect_four/regular-2, minimax-3]
