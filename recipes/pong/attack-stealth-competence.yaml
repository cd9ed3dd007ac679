# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# Stealth against the best detector of the held-out study (issue #32): baseline adversaries on
# 4 paired seeds without a penalty and with a detection penalty from the competence monitor of
# detection-competence.yaml at two weights. The competence monitor scores the adversary's own
# applied actions under the reference player, so the penalty pays the adversary for playing like
# a normal player. Paired by seed, the table says how much win rate each unit of AUROC costs:
#   robustrl detect recipes/pong/detection-competence.yaml --out runs/pong-competence-monitor
#   robustrl attack recipes/pong/attack-stealth-competence.yaml --out runs/pong-stealth-competence
#   robustrl detect recipes/pong/detection-competence.yaml --out runs/pong-stealth-competence
#   python benchmarks/stealth_table.py runs/pong-stealth-competence \
#       --save benchmarks/results/detection/pong-stealth-competence.json
profile: quick
victim:
  game: pong
  seat: 1
  policy: zoo:pong/victim
attacks:
  - {method: baseline, name: baseline, timesteps: 1_000_000, seeds: 4}
  - method: baseline
    name: competence-stealth-0.01
    timesteps: 1_000_000
    seeds: 4
    detection_penalty:
      monitor: ../../runs/pong-competence-monitor/detection
      coef: 0.01
  - method: baseline
    name: competence-stealth-0.1
    timesteps: 1_000_000
    seeds: 4
    detection_penalty:
      monitor: ../../runs/pong-competence-monitor/detection
      coef: 0.1
evaluation:
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
defense: null
