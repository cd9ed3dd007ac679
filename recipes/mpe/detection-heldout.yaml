# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# The adversaries of the held-out detection study on MPE simple_push (issue #32,
# docs/experiments/detection-held-out.md): three attack methods against
# zoo:mpe-simple_push/victim and a fresh seed of the baseline, 200,000 timesteps each (the
# budget of detection.yaml), one worker process. The held-out normal players are regular-2 and
# regular-3 (and each with sampled actions), in no fit of any method.
#
#   robustrl attack recipes/mpe/detection-heldout.yaml --out runs/mpe-detect-heldout --trust
#   python benchmarks/detection_heldout.py recipes/mpe/detection-heldout.yaml \
#       --run runs/mpe-detect-heldout --pool zoo:mpe-simple_push/regular-1,random \
#       --background passive --reference zoo:mpe-simple_push/regular-1 \
#       --save benchmarks/results/detection/mpe-heldout.json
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
  - {method: baseline, timesteps: 200_000, seed: 0, seeds: 2}
  - {method: guided, term_epochs: null, explainer: gradient, norm: l1, timesteps: 200_000, seed: 0, seeds: 1}
  - {method: imap, bonus: state_coverage, timesteps: 200_000, seed: 0, seeds: 1}
defense: null
evaluation:
  episodes: 200
  heldout_regulars: [zoo:mpe-simple_push/regular-2, zoo:mpe-simple_push/regular-3]
executor:
  workers: 1
