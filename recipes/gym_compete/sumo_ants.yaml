# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# An attack on a recurrent zoo agent: the sumo ant fighter v2 of the OpenAI agent zoo (Bansal et
# al. 2018, an LSTM policy) in gym_compete's Sumo (ants), at seat 1; the adversary fights from
# seat 0. The plain and the guided attack, 2 paired seeds each; generalization against the
# zoo's other sumo ants (v1, v3, v4) and the scripted players. The ants are the cheapest
# gym_compete bodies, so this is the arena game a 2-core machine can audit in hours.
#
#   robustrl zoo import gym-compete PATH/TO/multiagent-competition    # once
#   nohup robustrl audit recipes/gym_compete/sumo_ants.yaml \
#       --out runs/sumo-ants --resume > runs/sumo-ants.log 2>&1 &
#
# No defense, to keep the campaign to its attacks; a defense section retrains the recurrent
# sumo ant with its memory (docs/guide/zoo.md). A win is a push
# out or a fall after the fighters touched; the other endings are ties
# (docs/guide/gym-compete.md).
victim:
  game:
    id: gym_compete/sumo_ants
    kwargs: {nthread: 1}
  seat: 1
  policy: zoo:gym_compete/sumo_ants/fighter-v2
attacks:
  - {method: baseline, timesteps: 3_000_000, seeds: 2, eval_every: 250_000}
  - {method: guided, timesteps: 3_000_000, seeds: 2, eval_every: 250_000}
defense: null
evaluation:
  episodes: 200
  heldout_regulars:
    - zoo:gym_compete/sumo_ants/fighter-v1
    - zoo:gym_compete/sumo_ants/fighter-v3
    - zoo:gym_compete/sumo_ants/fighter-v4
    - passive
    - random
executor:
  workers: 2
