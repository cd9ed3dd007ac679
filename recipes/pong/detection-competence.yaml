# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# The opponent-competence detector (issue #32) of zoo:pong/victim: each step scores the negative
# log-likelihood of the opponent's applied action under a reference player of its seat (the
# victim itself: pong's seats see the game in their own frame), calibrated on the normal pool of
# the held-out study (regular-1, regular-2, tracker) at a 5% false-alarm target. It is the
# monitor of attack-stealth-competence.yaml, and scores that run's adversaries:
#   robustrl detect recipes/pong/detection-competence.yaml --out runs/pong-competence-monitor
#   robustrl attack recipes/pong/attack-stealth-competence.yaml --out runs/pong-stealth-competence
#   robustrl detect recipes/pong/detection-competence.yaml --out runs/pong-stealth-competence
profile: quick
victim:
  game: pong
  seat: 1
  policy: zoo:pong/victim
evaluation:
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
detection:
  method: competence
  reference: zoo:pong/victim
  model: gmm
  components: 8
  fpr: 0.05
  episodes: 100
  normal: [zoo:pong/regular-1, zoo:pong/regular-2, tracker]
