# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# Baseline against guided on connect four, paired over 6 training seeds (the same seeds for both),
# against the shipped first-moving victim sampling its moves (as in victim.yaml). Attacks only:
#   robustrl attack recipes/connect_four/attack-baseline-vs-guided.yaml --out runs/c4-attacks
# The adversaries reach 50% within tens of thousands of plies, so the curve is evaluated every
# 8,192 plies (one rollout) and the budget is 100k plies.
victim:
  game:
    id: pettingzoo.classic.connect_four_v3:env
    trust: true
  seat: 0
  policy: zoo:connect_four/victim
  deterministic: false
attacks:
  - {method: baseline, timesteps: 100_000, seeds: 6, seed: 100, eval_every: 8_192}
  - {method: guided, timesteps: 100_000, seeds: 6, seed: 100, eval_every: 8_192}
defense: null
evaluation:
  episodes: 200
  heldout_regulars: [random]
