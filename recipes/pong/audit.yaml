# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# A complete pong audit with every section written out: two attacks, a defense over three
# episode mixes, evaluation against held-out regular agents, two local workers.
profile: quick
victim:
  game: {id: pong}
  seat: 1
  policy: zoo:pong/victim
  deterministic: true
attacks:
  - {method: baseline, timesteps: 1_000_000, seeds: 3}
  - {method: guided, explainer: integrated_gradients, norm: l1, timesteps: 1_000_000, seeds: 3}
defense:
  mixes: [0.0, 0.5, 0.8]
  timesteps: 1_000_000
  regulars: [zoo:pong/regular-1, zoo:pong/regular-2]
evaluation:
  episodes: 500
  heldout_regulars: [zoo:pong/regular-3, zoo:pong/regular-4]
executor: {kind: local, workers: 2}
report:
  out: runs/pong-audit
  formats: [html, md, json]
