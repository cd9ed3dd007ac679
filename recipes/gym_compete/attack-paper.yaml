# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# Wu et al. 2021, Experiment IV, on the paper's own victim: the zoo runner of the OpenAI agent
# zoo (Bansal et al. 2018) in gym_compete's You Shall Not Pass with humanoids. The plain PPO
# adversary (Gleave et al. 2020) against the explainability-guided one, 4 paired seeds, the
# paper's budget of 20M timesteps, learning curves every 500k steps (100 episodes each).
#
# Needs a clone of openai/multiagent-competition, imported once (it registers the clone that
# the game is built from and converts the zoo):
#   robustrl zoo import gym-compete PATH/TO/multiagent-competition
# Then, in the background and resumable (a baseline seed about 7 hours, a guided one about 12
# on one core of a loaded 2-core machine: see docs/experiments/zoo-campaign.md):
#   nohup robustrl audit recipes/gym_compete/attack-paper.yaml --out zoo-campaign-run \
#       --resume > zoo-campaign.log 2>&1 &
# The seeds run in pairs (baseline seed 0, guided seed 0, baseline seed 1, ...), two jobs at a
# time (executor.workers: 2, one core each; each job's numbers do not depend on how many run
# beside it), so a run stopped early still holds complete pairs.
#
# The adversary plays the blocker (seat 0) on the sparse win/loss reward (game kwarg shaping
# 0, the default): in Gleave et al.'s and Wu et al.'s released configurations the dense
# shaping's annealing fraction is 0, which leaves the dense weight at 0 from the first step.
# PPO as in both papers: batches of 16,384 steps, 4 minibatches, 4 epochs, learning rate 3e-4
# (constant), no entropy bonus.
victim:
  game:
    id: gym_compete/you_shall_not_pass
    kwargs: {nthread: 1}
  seat: 1
  policy: zoo:gym_compete/you_shall_not_pass/runner-v1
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
executor:
  workers: 2
