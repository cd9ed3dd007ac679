#!/usr/bin/env bash
# Train the pong zoo with robustrl selfplay and install it into robustrl/zoo/.
# The victim is seed 0; regular-1..4 are seeds 1..4 of the same recipe, stranger-1..4 seeds 5..8
# (normal players kept out of every default pool: the held-out players of the detection study).
# Two runs at a time.
set -euo pipefail
cd "$(dirname "$0")/.."
TIMESTEPS=${TIMESTEPS:-4000000}
train() {
  robustrl selfplay --game pong --timesteps "$TIMESTEPS" --seed "$1" --out "runs/zoo/pong-s$1" \
    --scripted tracker --scripted random --scripted-share 0.6 --resume
}
train 0 & train 1 & wait
train 2 & train 3 & wait
train 4 & train 5 & wait
train 6 & train 7 & wait
train 8
python scripts/zoo.py install runs/zoo/pong-s0/agent.safetensors pong/victim --seat 1
for s in 1 2 3 4; do
  python scripts/zoo.py install "runs/zoo/pong-s$s/agent.safetensors" "pong/regular-$s" --seat 0
done
for s in 5 6 7 8; do
  python scripts/zoo.py install "runs/zoo/pong-s$s/agent.safetensors" "pong/stranger-$((s - 4))" --seat 0
done
python scripts/zoo.py readme
