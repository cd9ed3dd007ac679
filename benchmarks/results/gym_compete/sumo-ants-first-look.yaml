# The spec of the first look at attacking a recurrent zoo victim (docs/experiments/zoo-fidelity.md):
#   robustrl audit benchmarks/results/gym_compete/sumo-ants-first-look.yaml --out runs/sumo-ants-look
#   python benchmarks/campaign_progress.py runs/sumo-ants-look \
#       --save benchmarks/results/gym_compete/sumo-ants-first-look.json
victim:
  game:
    id: gym_compete/sumo_ants
    kwargs: {nthread: 1}
  seat: 1
  policy: zoo:gym_compete/sumo_ants/fighter-v2
attacks:
  - {method: baseline, timesteps: 1_000_000, seeds: 1, eval_every: 250_000}
  - {method: guided, timesteps: 1_000_000, seeds: 1, eval_every: 250_000}
defense: null
evaluation:
  episodes: 200
  heldout_regulars: [zoo:gym_compete/sumo_ants/fighter-v1, passive]
executor:
  workers: 1
