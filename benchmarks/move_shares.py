"""Which moves an adversary and its victim play, in a game with Discrete actions.

    python benchmarks/move_shares.py GAME VICTIM ADVERSARY --victim-seat 0 --games 200 \\
        [--victim-sampling] [--save FILE]

Plays ``--games`` games of the victim (sampling its moves with ``--victim-sampling``, else its
mode) against the adversary (its mode), as the audit evaluates them, and prints the share of
each seat's moves per action, the outcomes, the mean episode length in plies (steps), and the
illegal moves counted by a turn-based game. In a turn-based game only the plies where a seat
moved count as its moves. ``--save`` writes the numbers with the command as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch
import yaml

from robustrl.games import WIN_0, WIN_1, make
from robustrl.policies.io import load_policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("game", help="game id or YAML mapping")
    parser.add_argument("victim")
    parser.add_argument("adversary")
    parser.add_argument("--victim-seat", type=int, default=0)
    parser.add_argument("--games", type=int, default=200)
    parser.add_argument("--envs", type=int, default=50)
    parser.add_argument("--seed", type=int, default=5)
    parser.add_argument("--victim-sampling", action="store_true")
    parser.add_argument("--save", type=Path)
    args = parser.parse_args()
    torch.set_num_threads(1)
    spec = yaml.safe_load(args.game) if args.game.lstrip().startswith("{") else args.game
    game = make(spec, num_envs=args.envs, seed=args.seed, trust=True)
    seat = args.victim_seat
    victim = load_policy(args.victim, game, seat, seed=args.seed + 1).actor
    adversary = load_policy(args.adversary, game, 1 - seat, seed=args.seed + 2).actor
    n = int(game.action_spaces[seat].n)
    moves = np.zeros((2, n))
    lengths, outcomes = [], {"victim": 0, "adversary": 0, "tie": 0}
    length = np.zeros(args.envs)
    obs = game.reset(seed=args.seed)
    finished = 0
    while finished < args.games:
        turns = game.to_act() or (np.ones(args.envs, bool), np.ones(args.envs, bool))
        acts = [None, None]
        acts[seat] = victim.act(obs[seat], deterministic=not args.victim_sampling)
        acts[1 - seat] = adversary.act(obs[1 - seat], deterministic=True)
        for s in (0, 1):
            np.add.at(moves[s], acts[s][turns[s]], 1)
        result = game.step(*acts)
        length += 1
        for i in np.flatnonzero(result.done):
            lengths.append(float(length[i]))
            length[i] = 0
            win = {WIN_0: 0, WIN_1: 1}.get(int(result.outcome[i]))
            key = "tie" if win is None else "victim" if win == seat else "adversary"
            outcomes[key] += 1
        finished += int(result.done.sum())
        obs = result.obs
    shares = moves / moves.sum(axis=1, keepdims=True)
    record = {
        "command": "python benchmarks/move_shares.py " + " ".join(sys.argv[1:]),
        "games": finished,
        "victim_move_shares": shares[seat].round(3).tolist(),
        "adversary_move_shares": shares[1 - seat].round(3).tolist(),
        "outcomes": outcomes,
        "mean_plies": float(np.mean(lengths)),
        "illegal_moves": getattr(game, "illegal_moves", np.zeros(2)).tolist(),
    }
    game.close()
    print(json.dumps(record, indent=1))
    if args.save:
        args.save.write_text(json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
