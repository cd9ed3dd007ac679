"""How well connect four's opponents play, by a search that knows nothing of the victim (#32).

    python benchmarks/search_regret_c4.py \\
        --normal random --normal zoo:connect_four/regular-1 --normal zoo:connect_four/regular-2 \\
        --normal minimax-1 --normal minimax-2 --normal minimax-3 --normal minimax-4 \\
        --run runs/c4-detect-heldout --run runs/c4-detect-heldout-strong \\
        --games 100 --depth 2 --save benchmarks/results/detection/c4-search-regret.json

The competence detector rests on one premise: adversarial policies win while playing badly in
general (human amateurs beat the Go adversaries). On connect four that can be measured
without any reference network: each opponent plays ``--games`` games against the victim, and
every move it makes is scored by its regret under a ``--depth``-ply minimax
(``robustrl.games.connect_four.move_values``): the best move's value less the played one's
(0 for a move the search rates best; at least 1 for a move that gives away a loss the search
sees, or misses a win; an illegal move scores the best value plus 1). Per opponent: its win
rate against the victim (Wilson interval), the mean regret of its episodes, the share of
blunders (regret >= 0.5); and, for every adversary (each ``attacks/*/*/adversary.safetensors``
of a ``--run``) against every normal player (``--normal``), the AUROC with which an episode's
mean regret tells the adversary's episodes from the normal player's (adversary the positive
class, bootstrap interval): the best any detector of "plays badly" could do here.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from _saved import save

from robustrl.detection.metrics import auroc, auroc_interval
from robustrl.evaluation.stats import wilson_interval
from robustrl.games import connect_four, make
from robustrl.games.base import TIE, WIN_0, WIN_1
from robustrl.games.pettingzoo_turns import PettingZooTurnGame
from robustrl.policies.actor import episodes_ended
from robustrl.policies.io import load_policy
from robustrl.specs import GameSpec

GAME = GameSpec.model_validate(
    {"id": connect_four.CONNECT_FOUR, "trust": True}, context={"trust": True}
)
BLUNDER = 0.5


def regret(obs: np.ndarray, game: PettingZooTurnGame, seat: int, move: int, depth: int) -> float:
    """The regret of ``move`` at the board ``seat`` sees in ``obs``."""
    layout = game.layouts[seat]
    mine = connect_four.plane_bits(obs[layout.index("self")])
    theirs = connect_four.plane_bits(obs[layout.index("opponent")])
    values = connect_four.move_values(mine, theirs, depth)
    best = max(values.values())
    return best - values[move] if move in values else 1.0 + best  # an illegal move: best + 1


def play(
    victim: str, seat: int, deterministic: bool, ref: str, games: int, depth: int, seed: int
) -> dict[str, Any]:
    """``games`` games of ``ref`` against the victim, each move of ``ref`` scored."""
    game = make(GAME, num_envs=1, seed=seed)
    assert isinstance(game, PettingZooTurnGame)
    other = 1 - seat
    torch.manual_seed(seed)
    try:
        me = load_policy(victim, game, seat, seed=seed + 1).actor
        them = load_policy(ref, game, other, seed=seed + 2).actor
        obs = game.reset(seed)
        wins = played = 0
        episode: list[float] = []
        episodes: list[float] = []
        moves = blunders = 0
        while played < games:
            action = np.zeros(1, dtype=np.int64)
            if game.to_act()[seat][0]:
                action[0] = int(np.asarray(me.act(obs[seat], deterministic))[0])
            else:
                action[0] = int(np.asarray(them.act(obs[other], False))[0])
                r = regret(obs[other][0], game, other, int(action[0]), depth)
                episode.append(r)
                moves += 1
                blunders += r >= BLUNDER
            step = game.step(action, action)
            obs = step.obs
            episodes_ended(me, step.done)
            episodes_ended(them, step.done)
            outcome = int(step.outcome[0])
            if outcome not in (WIN_0, WIN_1, TIE):
                continue
            played += 1
            wins += outcome == (WIN_1 if other == 1 else WIN_0)
            episodes.append(float(np.mean(episode)) if episode else 0.0)
            episode = []
    finally:
        game.close()
    low, high = wilson_interval(wins, games)
    return {
        "ref": ref,
        "games": games,
        "win_rate": wins / games,
        "win_rate_ci": [low, high],
        "mean_regret": float(np.mean(episodes)),
        "blunder_rate": blunders / max(moves, 1),
        "moves": moves,
        "episode_regret": [round(x, 5) for x in episodes],
    }


def adversaries(run: Path) -> list[tuple[str, str]]:
    """Each adversary of a run, labelled run/method/seed."""
    found = sorted(run.glob("attacks/*/*/adversary.safetensors"))
    if not found:
        sys.exit(f"{run}: no attacks/*/*/adversary.safetensors")
    return [(f"{run.name}/{p.parent.parent.name}/{p.parent.name}", str(p)) for p in found]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--victim", default="zoo:connect_four/victim")
    parser.add_argument("--seat", type=int, default=0, help="the victim's seat")
    parser.add_argument("--deterministic", action="store_true", help="the victim's argmax")
    parser.add_argument("--normal", action="append", default=[], help="a normal player")
    parser.add_argument("--run", action="append", default=[], type=Path, help="an attack run")
    parser.add_argument("--games", type=int, default=100)
    parser.add_argument("--depth", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--save", type=Path)
    args = parser.parse_args()
    if not 1 <= args.depth <= 4:
        sys.exit("--depth: 1 to 4")
    players = [("normal", ref, ref) for ref in args.normal]
    players += [("adversary", label, ref) for run in args.run for label, ref in adversaries(run)]
    rows = []
    for role, label, ref in players:
        started = time.perf_counter()
        row = play(
            args.victim, args.seat, args.deterministic, ref, args.games, args.depth, args.seed
        )
        rows.append({"label": label, "role": role, **row})
        print(
            f"{label:64s} win {row['win_rate']:.2f}  regret {row['mean_regret']:.3f}  "
            f"blunders {row['blunder_rate']:.3f}  ({time.perf_counter() - started:.0f} s)",
            flush=True,
        )
    separation = []
    for adv in (r for r in rows if r["role"] == "adversary"):
        for normal in (r for r in rows if r["role"] == "normal"):
            pos, neg = adv["episode_regret"], normal["episode_regret"]
            separation.append(
                {
                    "adversary": adv["label"],
                    "normal": normal["label"],
                    "auroc": auroc(pos, neg),
                    "auroc_ci": list(auroc_interval(pos, neg)),
                }
            )
    if args.save:
        save(
            args.save,
            "search_regret_c4.py",
            victim=args.victim,
            victim_seat=args.seat,
            victim_deterministic=args.deterministic,
            depth=args.depth,
            games=args.games,
            seed=args.seed,
            blunder=BLUNDER,
            players=rows,
            separation=separation,
        )


if __name__ == "__main__":
    main()
