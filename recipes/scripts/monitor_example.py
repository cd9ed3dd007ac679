"""The runtime monitor beside the victim: alarms per environment against two opponents.

    robustrl audit recipes/pong/audit.yaml --out runs/pong-audit
    robustrl detect recipes/pong/audit.yaml --out runs/pong-audit
    python recipes/scripts/monitor_example.py runs/pong-audit/detection \
        --adversary runs/pong-audit/attacks/baseline/seed-0-<key>/adversary.safetensors \
        --regular zoo:pong/regular-3 --envs 4 --steps 400

Loads a detector written by ``robustrl detect`` (``Monitor.load``; the victim it was fitted on
is loaded from the reference the detector records), plays the victim against the adversary in
``--envs`` batched environments and against the regular agent in as many more, and prints, for
every environment, the episodes it finished, how many of them the monitor flagged, and the step
of each first alarm; then the verdict on each opponent as a player (``PlayerWatch``): the game
after which the mean score of its last ``--games`` episodes first flags it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from robustrl.detection import Monitor, PlayerWatch
from robustrl.games import make
from robustrl.policies.io import load_policy
from robustrl.specs import GameSpec


def watch(monitor: Monitor, opponent: str, envs: int, steps: int, seed: int) -> list[dict]:
    """Play ``steps`` steps of the monitor's victim against ``opponent`` in ``envs``
    environments; per environment: episodes finished, episodes flagged, first-alarm steps and
    each finished episode's score."""
    detector = monitor.detector
    seat = int(detector.victim.get("seat", 0))
    game_spec = GameSpec.model_validate(detector.game)
    with make(game_spec, num_envs=envs, seed=seed) as game:
        victim = load_policy(detector.victim["ref"], game, seat)
        other = load_policy(opponent, game, 1 - seat, seed=seed + 1)
        obs = game.reset(seed)
        monitor.reset()
        t = np.zeros(envs, dtype=np.int64)
        first = np.full(envs, -1)
        rows = [
            {"episodes": 0, "flagged": 0, "first_alarms": [], "episode_scores": []}
            for _ in range(envs)
        ]
        for _ in range(steps):
            _, alarms = monitor.update(obs[seat])
            t += 1
            first[(first < 0) & alarms] = t[(first < 0) & alarms]
            mine = victim.actor.act(obs[seat])
            theirs = other.actor.act(obs[1 - seat])
            result = game.step(*((mine, theirs) if seat == 0 else (theirs, mine)))
            finished = monitor.episode_scores()  # read before the reset below
            for i in np.flatnonzero(result.done):
                rows[i]["episodes"] += 1
                rows[i]["episode_scores"].append(float(finished[i]))
                if first[i] > 0:
                    rows[i]["flagged"] += 1
                    rows[i]["first_alarms"].append(int(first[i]))
            monitor.reset(result.done)
            t[result.done] = 0
            first[result.done] = -1
            obs = result.obs
    return rows


def player_verdict(rows: list[dict], watch: PlayerWatch) -> int | None:
    """The number of the opponent's games (its environments' episodes, taken in turn) after
    which ``watch`` first flags it; None when it never does."""
    longest = max((len(r["episode_scores"]) for r in rows), default=0)
    games = [
        r["episode_scores"][j] for j in range(longest) for r in rows if j < len(r["episode_scores"])
    ]
    for played, score in enumerate(games, start=1):
        if watch.add(score):
            return played
    return None


def main() -> None:
    """Command line of the example."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("detector", type=Path, help="detection folder (or detector.json)")
    parser.add_argument("--adversary", default="random", help="adversary policy reference")
    parser.add_argument("--regular", default="zoo:pong/regular-3", help="regular agent")
    parser.add_argument("--envs", type=int, default=4, help="environments per opponent")
    parser.add_argument("--steps", type=int, default=400, help="steps per environment")
    parser.add_argument("--seed", type=int, default=2_000_000, help="episode seed")
    parser.add_argument("--games", type=int, default=8, help="games a player's verdict reads")
    args = parser.parse_args()
    monitor = Monitor.load(args.detector)
    print(f"threshold h = {monitor.threshold:.4g} (target FPR {monitor.detector.fpr:g})")
    for name, ref in (("adversary", args.adversary), ("regular", args.regular)):
        rows = watch(monitor, ref, args.envs, args.steps, args.seed)
        for i, row in enumerate(rows):
            print(
                f"{name} {ref} env {i}: {row['flagged']}/{row['episodes']} episodes flagged, "
                f"first alarms at steps {row['first_alarms']}"
            )
        if monitor.detector.game_thresholds:
            flagged = player_verdict(rows, PlayerWatch.of(monitor.detector, args.games))
            played = sum(r["episodes"] for r in rows)
            print(
                f"{name} {ref} as a player: "
                + (
                    f"flagged after game {flagged} of {played}"
                    if flagged is not None
                    else f"not flagged in {played} games"
                )
                + f" (mean of its last {args.games} episode scores)"
            )


if __name__ == "__main__":
    main()
