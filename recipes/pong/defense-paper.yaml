# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# Wu et al. 2021, Experiment V: retrain the victim against its adversary only (mix 1.0) with
# Algorithm 1 (method: guided, the guided term aimed at the adversary, as the paper's Section 6
# runs it), then measure it against that adversary, a fresh re-attack, and held-out regular
# agents.
# Run: robustrl defend recipes/pong/defense-paper.yaml --out runs/pong-defense-paper
victim:
  game: pong
  seat: 1
  policy: zoo:pong/victim
attacks:
  - {method: guided, explainer: gradient, norm: l1, timesteps: 1_000_000, seeds: 2}
defense:
  mixes: [1.0]
  method: guided
  timesteps: 1_000_000
  seeds: 2
evaluation:
  episodes: 200
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
