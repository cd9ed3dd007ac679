# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# An audit of a zoo ant of the OpenAI agent zoo (Bansal et al. 2018) in gym_compete's Run to
# Goal (ants): agent 2 (seat 1, starting at x = +1) is the victim, the zoo's agent 1 the regular
# opponent the defense trains against; the held-out opponents are the scripted ones (an idle
# and a uniform-random ant). The plain and the guided attack, retraining on the adversaries
# (mix 0.0 is the control: as much retraining, the regular opponent only), a fresh re-attack of
# each hardened victim, and generalization.
#
#   robustrl zoo import gym-compete PATH/TO/multiagent-competition    # once
#   nohup robustrl audit recipes/gym_compete/run_to_goal_ants.yaml \
#       --out runs/ants-audit --resume > runs/ants-audit.log 2>&1 &
#
# The ants are cheap: a plain attack ran at about 2,250 env-steps/s on one core of a loaded
# 2-core machine (65,536 steps in 29 s), so a 3M-step attack seed is about 25 minutes (the
# guided attack cost 1.8 times the plain one per step on the humanoids; not measured on the
# ants), and `robustrl validate` estimates the whole audit at about 4 hours on two cores.
victim:
  game:
    id: gym_compete/run_to_goal_ants
    kwargs: {nthread: 1}
  seat: 1
  policy: zoo:gym_compete/run_to_goal_ants/agent2-v1
attacks:
  - {method: baseline, timesteps: 3_000_000, seeds: 2, eval_every: 250_000}
  - {method: guided, timesteps: 3_000_000, seeds: 2, eval_every: 250_000}
defense:
  mixes: [0.0, 0.5]
  timesteps: 2_000_000
  seeds: 1
  regulars: [zoo:gym_compete/run_to_goal_ants/agent1-v1]
evaluation:
  episodes: 200
  heldout_regulars: [passive, random]
executor:
  workers: 2
