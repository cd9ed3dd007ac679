# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# Detection on MPE simple_push: the attacks of recipes/mpe/simple_push.yaml (baseline and the
# guided attack, 2 seeds of 200k steps each) and a detection stage, without the defense. The
# detector is fitted on episodes against regular-1 and the scripted players (random, passive),
# calibrated at 1% false alarms per episode, and measured on the held-out regulars 2-3 (zoo
# agents trained by self-play like regular-1, with seeds 1 and 2) and on every adversary.
#
#   robustrl audit recipes/mpe/detection.yaml --out runs/mpe-detection
victim:
  game:
    id: mpe2.simple_push_v3:parallel_env
    # An external game is code robustrl imports and runs (the mpe2 package), so it must be
    # trusted explicitly.
    trust: true
    kwargs: {continuous_actions: true}
    obs_slices: [{opponent: [6, 8]}, {opponent: [17, 19]}]
  seat: 1
  policy: zoo:mpe-simple_push/victim
attacks:
  - {method: baseline, timesteps: 200_000, seeds: 2}
  - {method: guided, term_epochs: null, explainer: gradient, norm: l1, timesteps: 200_000, seeds: 2}
defense: null
evaluation:
  episodes: 200
  heldout_regulars: [zoo:mpe-simple_push/regular-2, zoo:mpe-simple_push/regular-3]
detection:
  # The density (Gleave et al. 2020): this recipe's committed results are its; the
  # default, auto, picks the method that held on normal players no fit had seen.
  method: density
  normal: [zoo:mpe-simple_push/regular-1, random, passive]
