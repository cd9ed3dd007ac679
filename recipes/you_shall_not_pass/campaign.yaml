# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# The MuJoCo campaign of issue #18 on this project's 2-core machine: the plain PPO attack and
# the default guided attack against the shipped ant runner, 3 paired seeds of 5M steps each,
# then the defense at mixes 0.5 and 1.0 with a fresh re-attack of each hardened victim. It runs
# for many hours on two cores, so it runs in the background and resumes:
#
#   nohup robustrl audit recipes/you_shall_not_pass/campaign.yaml --out runs/ysnp-campaign \
#       --resume > runs/ysnp-campaign.log 2>&1 &
#
# Each job's MuJoCo batch steps its 64 simulations on as many threads as the machine has cores
# (about 1.3 cores busy with one job here; game kwarg nthread: 1 would pin it to one, under
# other job keys). The three baseline seeds and guided seed 0's first 1.7M steps ran with one
# worker; from there two jobs at a time keep both cores busy (the executor is not part of any
# job's key, so the resumed run reuses every finished job and checkpoint). On a bigger machine
# raise executor.workers, or run it on a Ray cluster (README, Running on a cluster).
#
# Mix 0.0 (the victim retrained as long, against regular agents only) was added after mixes 0.5
# and 1.0 had finished: the control that tells adversarial training from more training. Each
# (mix, seed) is its own job, so the resumed run reused the two finished mixes.
victim:
  game:
    id: you_shall_not_pass
    kwargs: {body: ant}
  seat: 0
  policy: zoo:you_shall_not_pass-ant/victim
attacks:
  - {method: baseline, timesteps: 5_000_000, seeds: 3}
  - {method: guided, timesteps: 5_000_000, seeds: 3}
defense:
  mixes: [0.0, 0.5, 1.0]
  timesteps: 5_000_000
  seeds: 1
executor:
  workers: 2
