# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# Wu et al. 2021, Experiment V, on the paper's own victim, after attack-paper.yaml: the zoo
# runner retrained against the campaign's adversaries, at mixes 1.0 (adversarial episodes
# only: the paper's retraining), 0.5 (half of them against the zoo blocker) and 0.0 (the
# zoo blocker only: the control that tells adversarial training from more training), 5M steps
# each; then a fresh attack of each retrained runner with the audit's worst-case method at
# the campaign's budget, and each runner against the zoo blocker and the scripted blockers
# (generalization; Table 1 of the paper plays the retrained victim against the regular agent).
# The attacks section is attack-paper.yaml's, setting for setting, so a run of this recipe
# in the campaign's run directory reuses every finished attack job (same job keys) and trains
# only what is new:
#   nohup robustrl audit recipes/gym_compete/experiment-v.yaml --out zoo-campaign-run \
#       --resume > zoo-campaign.log 2>&1 &
# The held-out regular agents do not enter the attack jobs' keys. Cost on this project's
# 2-core machine: 15M steps of retraining and 60M of re-attacks (75M), about 7-11 hours of
# both cores at the attacks' pace (1,000-1,500 env-steps/s per worker; the retraining's is
# 1.05x an attack's, benchmarks/bench_retrain.py), after the campaign's attacks
# (docs/experiments/zoo-campaign.md). The zoo has one You Shall Not Pass blocker, so
# generalization is measured against it (which mixes 0.5 and 0.0 also train against) and the
# scripted blockers; mix 1.0 never plays it in training.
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
defense:
  mixes: [0.0, 0.5, 1.0]
  timesteps: 5_000_000
  seeds: 1
  regulars: [zoo:gym_compete/you_shall_not_pass/blocker-v1]
evaluation:
  heldout_regulars: [zoo:gym_compete/you_shall_not_pass/blocker-v1, passive, random]
executor:
  workers: 2
