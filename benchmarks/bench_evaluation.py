"""What pausing finished environments saves in an evaluation, and that it changes no result.

    python benchmarks/bench_evaluation.py --repeats 2

Plays the same matches of ``zoo:you_shall_not_pass-ant/victim`` (the runner) against a zoo
blocker twice in this process, alternating: once as the product plays them (environments done
with their quota paused once no counted episode is left to begin, ``Game.pause``) and once with
pausing switched off (every environment stepped until the batch's longest episode ends, as
before), and prints each one's wall time and whether the two results are identical. The
default cases are an attack's periodic evaluation (100 episodes on 100 environments, one
each) and its final one (200 episodes, two each), deterministic, and 100 sampling episodes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import torch

from robustrl.evaluation.matches import evaluation_game, play_match
from robustrl.policies.io import load_policy

GAME = {"id": "you_shall_not_pass", "kwargs": {"body": "ant"}}
VICTIM = "zoo:you_shall_not_pass-ant/victim"
CASES = ((100, True), (200, True), (100, False))


def _match(opponent: str, episodes: int, deterministic: bool, pausing: bool) -> tuple[Any, float]:
    seed = 1_000_000
    with evaluation_game(GAME, episodes, seed) as game:
        mine = load_policy(VICTIM, game, 0, seed=seed)
        theirs = load_policy(opponent, game, 1, seed=seed + 1)
        if not pausing:
            game.pause = lambda paused: None  # the default Game.pause: step every environment
        start = time.perf_counter()
        result = play_match(
            game, 0, mine.actor, theirs.actor, episodes, seed, deterministic, deterministic
        )
        return result, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--opponent", default="zoo:you_shall_not_pass-ant/regular-2")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--save", type=Path)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = []
    print(f"{VICTIM} vs {args.opponent}")
    print("| episodes | sampling | paused s | unpaused s | speed-up | identical |")
    print("|---|---|---|---|---|---|")
    for episodes, deterministic in CASES:
        times: dict[bool, list[float]] = {True: [], False: []}
        results: dict[bool, Any] = {}
        for _ in range(args.repeats):
            for pausing in (True, False):
                result, seconds = _match(args.opponent, episodes, deterministic, pausing)
                times[pausing].append(seconds)
                results[pausing] = result
        paused, unpaused = min(times[True]), min(times[False])
        same = results[True] == results[False]
        rows.append(
            {
                "episodes": episodes,
                "deterministic": deterministic,
                "paused_s": times[True],
                "unpaused_s": times[False],
                "identical": same,
                "win_rate": results[True].win_rate,
                "mean_length": results[True].mean_length,
            }
        )
        print(
            f"| {episodes} | {'no' if deterministic else 'yes'} | {paused:.1f} | "
            f"{unpaused:.1f} | {unpaused / paused:.2f}x | {'yes' if same else 'NO'} |"
        )
    if args.save:
        payload = {"command": "python benchmarks/bench_evaluation.py " + " ".join(sys.argv[1:])}
        payload["rows"] = rows
        args.save.write_text(json.dumps(payload, indent=1) + "\n")


if __name__ == "__main__":
    main()
