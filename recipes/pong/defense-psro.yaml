# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# PSRO hardening (issue #33) against zoo:pong/victim, paired by defense seed with the population
# defense (PFSP) and its mix-0.0 control in defense-population.yaml: the same attack, the same 4
# defense seeds, the same 2 rounds of 500k retraining steps (1M defender steps in all) and the
# same fresh re-attack seeds per round (defense_seed * 1000 + round * 100 + j). Each round
# measures the meta-game (the victim's versions x every adversary so far, win rates by play),
# trains the next version against the adversaries' Nash mixture at mix 0.5, and ships the
# versions' Nash mixture (round-R/victim.mixture.json), which the round's fresh seeds re-attack.
# Run:
#   robustrl defend recipes/pong/defense-psro.yaml --out runs/pong-defense-psro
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
  population_seeds: 2
  anchor_coef: 0.0
  retain_target: 0.9
evaluation:
  episodes: 200
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
