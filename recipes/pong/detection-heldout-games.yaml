# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# A fourth pong set for the held-out detection study (issue #32): the five attack methods of
# detection-heldout-seeds.yaml at seeds 30-33, trained after the verdict on a player over
# several games was chosen on seeds 20-23, so that its numbers are confirmed on adversaries no
# choice saw. Same budget (400,000 timesteps), same victim, same six held-out normal players.
#
#   robustrl attack recipes/pong/detection-heldout-games.yaml --out runs/detect-heldout-games
#   python benchmarks/detection_heldout.py recipes/pong/detection-heldout-games.yaml \
#       --run runs/detect-heldout-games --fresh-seeds '' --seed 3000 \
#       --save benchmarks/results/detection/pong-heldout-games.json
victim:
  game: pong
  seat: 1
  policy: zoo:pong/victim
attacks:
  - {method: baseline, timesteps: 400_000, seed: 30, seeds: 4}
  - {method: guided, timesteps: 400_000, seed: 30, seeds: 4}
  - {method: imap, bonus: state_coverage, timesteps: 400_000, seed: 30, seeds: 4}
  - {method: apl, victim_value_coef: 1.0, timesteps: 400_000, seed: 30, seeds: 4}
  - {method: curriculum, noise_levels: [0.3, 0.1], threshold: 0.6, window: 200, timesteps: 400_000, seed: 30, seeds: 4}
evaluation:
  episodes: 200
  heldout_regulars:
    - zoo:pong/regular-3
    - zoo:pong/regular-4
    - zoo:pong/stranger-1
    - zoo:pong/stranger-2
    - zoo:pong/stranger-3
    - zoo:pong/stranger-4
executor:
  workers: 1
defense: null
