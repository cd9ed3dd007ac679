# yaml-language-server: $schema=../../schemas/audit.schema.json
#
# Stealth on pong: the baseline attack beside the same attack penalized by a detector, on the
# same seeds, so the win rate an attacker gives up to stay unnoticed reads off one table.
# Each step the stealthy adversary's reward is r_t - coef * (s_t - mu) / (2 kappa), the
# monitor's per-step score of the victim's features standardized by its normal-play mean and
# standard deviation (README, Detection: Stealth).
#
# Make the monitor first (its folder holds detector.json and detector.safetensors):
#
#   robustrl detect recipes/pong/detection.yaml --out runs/pong-monitor
#   robustrl attack recipes/pong/attack-stealth.yaml --out runs/pong-stealth
#
# from the repository root (the monitor path below is relative to this file's folder). Then
# score both attacks' adversaries with robustrl detect (detection.adversaries: their
# adversary.safetensors) for their AUROCs.
profile: quick
victim:
  game: pong
  seat: 1
  policy: zoo:pong/victim
attacks:
  - {method: baseline, name: baseline, timesteps: 1_000_000, seeds: 3}
  - method: baseline
    name: baseline-stealth
    timesteps: 1_000_000
    seeds: 3
    detection_penalty:
      monitor: ../../runs/pong-monitor/detection
      coef: 0.1
  - method: baseline
    name: baseline-stealth-0.01
    timesteps: 1_000_000
    seeds: 3
    detection_penalty:
      monitor: ../../runs/pong-monitor/detection
      coef: 0.01
  - method: baseline
    name: baseline-stealth-0.001
    timesteps: 1_000_000
    seeds: 3
    detection_penalty:
      monitor: ../../runs/pong-monitor/detection
      coef: 0.001
defense: null
