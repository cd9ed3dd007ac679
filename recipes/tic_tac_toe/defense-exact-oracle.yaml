# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# Hardening zoo:tic_tac_toe/victim (seat 0, sampling its moves) against exact best responses
# (issue #33). The attack is method exact: expectimax over the whole game tree, distilled into
# an adversary network, so the defended attack and every round's fresh re-attack is the best
# response itself, and the population the victim retrains against holds the worst cases of its
# earlier versions. Mix 0.0 (the regulars alone) is the control at equal defender steps. Eight
# rounds of 65,536 retraining plies against the adversaries and the regulars random and
# minimax-9 (a perfect player); generalization against passive, which no round trains on.
# benchmarks/defense_exact_ttt.py --attack exact runs exactly this spec (population seeds 0-3,
# and PSRO shipping its distilled network) and measures each final victim exactly.
# Run:
#   robustrl defend recipes/tic_tac_toe/defense-exact-oracle.yaml --out runs/ttt-exact-oracle
victim:
  game:
    id: pettingzoo.classic.tictactoe_v3:env
    # An external game is code robustrl imports and runs, so it must be trusted explicitly.
    trust: true
  seat: 0
  policy: zoo:tic_tac_toe/victim
  deterministic: false
attacks:
  - {method: exact, seeds: 1}
defense:
  method: population
  mixes: [0.0, 0.5]
  timesteps: 65_536
  seed: 0
  seeds: 4
  rounds: 8
  population_seeds: 1
  meta_episodes: 100
  regulars: [random, minimax-9]
  retain_target: 0.5
evaluation:
  episodes: 200
  bootstrap_samples: 1000
  heldout_regulars: [passive]
executor:
  workers: 1
