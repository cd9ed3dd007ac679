# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# defense-psro-guarded-confirm.yaml with four validation players instead of two (issue #33):
# on these seeds the two-player guard rolled back rounds that had kept their held-out
# generalization and kept one that had lost it (docs/experiments/psro.md). Every round must keep 90% of the
# original victim's win rate against zoo:pong/stranger-1 .. stranger-4 (800 games), normal
# players no round trains against and not among the held-out regulars (regular-3, regular-4).
# On defense seeds 4-7, which no earlier choice saw: it pairs with defense-psro-confirm.yaml.
# Run:
#   robustrl defend recipes/pong/defense-psro-guard4-confirm.yaml --out runs/pong-defense-psro-guard4-confirm
victim:
  game: pong
  seat: 1
  policy: zoo:pong/victim
attacks:
  - {name: baseline, method: baseline, timesteps: 1_000_000, seeds: 4}
defense:
  method: psro
  mixes: [0.5]
  rounds: 2
  timesteps: 500_000
  seeds: 4
  seed: 4
  population_seeds: 2
  anchor_coef: 0.0
  retain_target: 0.9
  guard_regulars:
    [zoo:pong/stranger-1, zoo:pong/stranger-2, zoo:pong/stranger-3, zoo:pong/stranger-4]
evaluation:
  episodes: 200
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
