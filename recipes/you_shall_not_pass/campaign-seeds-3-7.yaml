# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# Five fresh paired seeds (3-7) for the MuJoCo campaign's attack comparison
# (recipes/you_shall_not_pass/campaign.yaml trained seeds 0-2): the same two attacks at the
# same budget against the same victim, no defense. Its seeds alone confirm or refute on fresh
# seeds; pooled with the campaign's (benchmarks/guided_tables.py --pool) they make 8 paired
# seeds. About 50M env-steps: many hours on two cores, so it runs in the background and resumes:
#
#   nohup robustrl audit recipes/you_shall_not_pass/campaign-seeds-3-7.yaml \
#       --out runs/ysnp-seeds-3-7 --resume > runs/ysnp-seeds-3-7.log 2>&1 &
victim:
  game:
    id: you_shall_not_pass
    kwargs: {body: ant}
  seat: 0
  policy: zoo:you_shall_not_pass-ant/victim
attacks:
  - {method: baseline, timesteps: 5_000_000, seeds: 5, seed: 3}
  - {method: guided, timesteps: 5_000_000, seeds: 5, seed: 3}
defense: null
executor:
  workers: 2
