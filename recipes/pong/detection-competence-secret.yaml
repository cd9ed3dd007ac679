# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# detection-competence.yaml with a reference the attacker does not know (issue #32): the
# stealth adversaries of attack-stealth-competence.yaml learned to play like the victim, the
# reference of the monitor they were penalized by; here the defender scores the opponent's
# actions under zoo:pong/stranger-1 instead, a normal player that is in no pool, no held-out
# set and no monitor. Same normal pool, held-out regulars and false-alarm target:
#   robustrl detect recipes/pong/detection-competence-secret.yaml --out runs/pong-stealth-secret
# (runs/pong-stealth-secret: the attack stage of runs/pong-stealth-competence, copied)
profile: quick
victim:
  game: pong
  seat: 1
  policy: zoo:pong/victim
evaluation:
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
detection:
  method: competence
  reference: zoo:pong/stranger-1
  model: gmm
  components: 8
  fpr: 0.05
  episodes: 100
  normal: [zoo:pong/regular-1, zoo:pong/regular-2, tracker]

