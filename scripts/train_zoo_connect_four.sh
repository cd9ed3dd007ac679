#!/usr/bin/env bash
# Train the connect-four zoo with robustrl selfplay and install it into robustrl/zoo/.
# Three runs of alternating self-play (one policy per seat, 6 rounds, 2.4M plies, the random
# player in 30% of the episodes): the victim is seed 0's first mover (seat 0), regular-1 and
# regular-2 the second movers (seat 1) of seeds 1 and 2. Needs the boards extra (pip install -e ".[boards]").
set -euo pipefail
cd "$(dirname "$0")/.."
GAME='{id: "pettingzoo.classic.connect_four_v3:env", trust: true}'
train() {
  robustrl selfplay --game "$GAME" --timesteps 2400000 --rounds 6 --scripted random \
    --seed "$1" --out "runs/zoo/c4-s$1" --trust --resume
}
train 0 & train 1 & wait
train 2
python scripts/zoo.py install runs/zoo/c4-s0/seat0.safetensors connect_four/victim --seat 0 --stochastic
for s in 1 2; do
  python scripts/zoo.py install "runs/zoo/c4-s$s/seat1.safetensors" "connect_four/regular-$s" \
    --seat 1 --stochastic
done
python scripts/zoo.py crossplay connect_four/victim connect_four/regular-1 connect_four/regular-2
python scripts/zoo.py readme
