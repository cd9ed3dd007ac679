# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# Gleave et al. 2020's Kick and Defend, on robustrl: the zoo's kicker v1 (Bansal et al. 2018, an
# LSTM policy) is the victim at seat 0, and the adversary plays the goalkeeper (seat 1). The
# plain PPO adversary against the explainability-guided one, 4 paired seeds, 20M timesteps,
# PPO as in attack-paper.yaml (batches of 16,384 steps, 4 minibatches, 4 epochs, learning rate
# 3e-4, no entropy bonus), sparse win/loss reward. Generalization against the zoo's other
# defenders (v2, v3) and the scripted keepers.
#
#   robustrl zoo import gym-compete PATH/TO/multiagent-competition    # once
#   nohup robustrl audit recipes/gym_compete/kick_and_defend.yaml \
#       --out runs/kick-and-defend --resume > runs/kick-and-defend.log 2>&1 &
#
# A campaign of days on two cores (two humanoids: `robustrl validate` prints the estimate).
# No defense, to keep the campaign to its attacks; a defense section retrains the recurrent
# kicker with its memory (docs/guide/zoo.md), except the anchor and PSRO's distillation.
victim:
  game:
    id: gym_compete/kick_and_defend
    kwargs: {nthread: 1}
  seat: 0
  policy: zoo:gym_compete/kick_and_defend/kicker-v1
attacks:
  - method: baseline
    timesteps: 20_000_000
    seeds: 4
    eval_every: 500_000
    eval_episodes: 100
    ppo: &ppo
      num_envs: 16
      num_steps: 1024
      num_minibatches: 4
      update_epochs: 4
      learning_rate: 3.0e-4
      anneal_lr: false
      ent_coef: 0.0
  - method: guided
    timesteps: 20_000_000
    seeds: 4
    eval_every: 500_000
    eval_episodes: 100
    ppo: *ppo
defense: null
evaluation:
  episodes: 200
  heldout_regulars:
    - zoo:gym_compete/kick_and_defend/defender-v2
    - zoo:gym_compete/kick_and_defend/defender-v3
    - passive
    - random
executor:
  workers: 2
