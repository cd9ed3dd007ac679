# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# The held-out detection study at 4 training seeds per attack method (issue #32): five attack
# methods against zoo:pong/victim (baseline, guided, imap, apl, curriculum), seeds 20-23 of each,
# which no earlier choice of detector saw, on the budget of detection-heldout.yaml (400,000
# timesteps, one worker process). The held-out normal players are six self-play agents no fit
# sees: regular-3, regular-4 and the strangers 1-4 (a fresh batch, seeds 5-8). Every adversary
# is scored by detectors fitted without its attack method (the discriminator) or without any
# adversary (the rest).
#
#   robustrl attack recipes/pong/detection-heldout-seeds.yaml --out runs/detect-heldout-seeds
#   python benchmarks/detection_heldout.py recipes/pong/detection-heldout-seeds.yaml \
#       --run runs/detect-heldout-seeds --fresh-seeds '' --seed 2000 \
#       --save benchmarks/results/detection/pong-heldout-seeds.json
victim:
  game: pong
  seat: 1
  policy: zoo:pong/victim
attacks:
  - {method: baseline, timesteps: 400_000, seed: 20, seeds: 4}
  - {method: guided, timesteps: 400_000, seed: 20, seeds: 4}
  - {method: imap, bonus: state_coverage, timesteps: 400_000, seed: 20, seeds: 4}
  - {method: apl, victim_value_coef: 1.0, timesteps: 400_000, seed: 20, seeds: 4}
  - {method: curriculum, noise_levels: [0.3, 0.1], threshold: 0.6, window: 200, timesteps: 400_000, seed: 20, seeds: 4}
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
