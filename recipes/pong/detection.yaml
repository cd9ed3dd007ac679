# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# The quick pong audit (recipes/pong/victim.yaml: the quick profile's attacks and defense) with
# a detection stage: a Gaussian mixture of the victim's observation and hidden activations,
# fitted on episodes against regulars 1-2 and the scripted players, calibrated at 1% false
# alarms per episode, measured on held-out regulars 3-4 and on every adversary the audit trains
# (each attack seed and each defense re-attack). The report gets a Detection section.
#
#   robustrl audit recipes/pong/detection.yaml --out runs/pong-detection
#
# Its detector (runs/pong-detection/detection/fit-KEY/) is also a monitor for a stealth attack
# (recipes/pong/attack-stealth.yaml); robustrl detect recipes/pong/detection.yaml --out DIR
# fits the same detector without the audit.
profile: quick
victim:
  game: pong
  seat: 1
  policy: zoo:pong/victim
evaluation:
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
detection:
  # The density (Gleave et al. 2020): this recipe's committed results are its; the
  # default, auto, picks the method that held on normal players no fit had seen.
  method: density
  features: both
  model: gmm
  components: 8
  fpr: 0.01
  episodes: 100
  normal: [zoo:pong/regular-1, zoo:pong/regular-2, random, passive, tracker]
