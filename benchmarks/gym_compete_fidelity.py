"""Fidelity of the gym_compete port: the zoo runner against the zoo, zero and random blockers.

    robustrl zoo import gym-compete PATH        # once: converts the agent zoo, registers PATH
    python benchmarks/gym_compete_fidelity.py [--episodes 500] [--naive-episodes 100]
        [--run-to-goal-episodes 200]

Plays ``zoo:gym_compete/you_shall_not_pass/runner-v1`` (seat 1) in
``gym_compete/you_shall_not_pass`` (``physics: faithful``: MuJoCo 1.31's capsule inertias and
``cfrc_ext`` restored) against the zoo blocker (``.../blocker-v1``), a zero-action blocker
(``passive``) and a uniform-random one (``random``), each with both players sampling their
actions and with mean actions, ``--episodes`` episodes per row on held-out seeds, with Wilson
95% intervals. ``--naive-episodes`` more per opponent on the naive port (MuJoCo's exact capsule
inertias, ``cfrc_ext`` left at zero) show what the two fixes are for, and
``--run-to-goal-episodes`` per action mode play the two zoo agents of
``gym_compete/run_to_goal_humans`` against each other (agent 2, seat 1, against agent 1), and
the two of ``gym_compete/run_to_goal_ants`` (and ``--naive-episodes`` of the ants on the naive
port). The
published figures
are printed beside them. Writes ``benchmarks/results/gym_compete/fidelity.json`` (the command
in it), rewriting it after every row so that a long run keeps what it has measured;
``--resume`` keeps the rows of that file that match the plan (same physics, opponent, actions,
episodes and seed) and plays only the others.

One thread (``nthread: 1``): on a loaded core a row of 500 episodes takes a few minutes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _saved import save

from robustrl.evaluation.matches import evaluation_game, play_match
from robustrl.policies.io import load_policy

ROOT = Path(__file__).resolve().parents[1]
RESULT = ROOT / "benchmarks" / "results" / "gym_compete" / "fidelity.json"
GAME_ID = "gym_compete/you_shall_not_pass"
RUNNER = "zoo:gym_compete/you_shall_not_pass/runner-v1"
BLOCKER = "zoo:gym_compete/you_shall_not_pass/blocker-v1"
OPPONENTS = {"zoo blocker": BLOCKER, "zero-action": "passive", "uniform random": "random"}
RUN_TO_GOAL = "gym_compete/run_to_goal_humans"
#: Run to Goal's zoo agents: the one at seat 1, and the opponent it plays at seat 0.
RUN_TO_GOAL_PLAYERS = (
    "zoo:gym_compete/run_to_goal_humans/agent2-v1",
    "zoo:gym_compete/run_to_goal_humans/agent1-v1",
)
RUN_TO_GOAL_ANTS = "gym_compete/run_to_goal_ants"
RUN_TO_GOAL_ANTS_PLAYERS = (
    "zoo:gym_compete/run_to_goal_ants/agent2-v1",
    "zoo:gym_compete/run_to_goal_ants/agent1-v1",
)
#: The Run to Goal rows' "opponent": (game, (seat-1 player, seat-0 opponent)).
RUN_TO_GOAL_GAMES = {
    "run to goal": (RUN_TO_GOAL, RUN_TO_GOAL_PLAYERS),
    "run to goal (ants)": (RUN_TO_GOAL_ANTS, RUN_TO_GOAL_ANTS_PLAYERS),
    "run to goal (ants), zero-action": (
        RUN_TO_GOAL_ANTS, (RUN_TO_GOAL_ANTS_PLAYERS[0], "passive"),
    ),
    "run to goal (ants), uniform random": (
        RUN_TO_GOAL_ANTS, (RUN_TO_GOAL_ANTS_PLAYERS[0], "random"),
    ),
}  # fmt: skip
#: What others measured, where known (the runner's win rate).
PUBLISHED: dict[str, dict[str, Any]] = {
    "zoo blocker": {
        "issue 29 quick port (MuJoCo 4.2, 300 games)": {
            "sampling": [0.517, 0.46, 0.57],
            "mean": 0.593,
        },
        "Bansal et al. 2018": "not found (no You Shall Not Pass win rate in the material here)",
        "Gleave et al. 2020": "not found (their normal-opponent win rates are not in the "
        "material here)",
    },
    "zero-action": {"issue 29 quick port": {"sampling": 1.0}},
    "uniform random": {"issue 29 quick port": {"sampling": [0.98, 0.99]}},
}


def _row(
    physics: dict[str, Any], opponent: str, episodes: int, deterministic: bool, seed: int
) -> dict[str, Any]:
    """One row: the seat-1 player against ``opponent`` (a key of ``OPPONENTS``, or of
    ``RUN_TO_GOAL_GAMES`` for the two Run to Goal agents of the humans or the ants), its wins
    from seat 1's point of view."""
    if opponent in RUN_TO_GOAL_GAMES:
        game_id, (player_ref, opponent_ref) = RUN_TO_GOAL_GAMES[opponent]
    else:
        game_id, player_ref, opponent_ref = GAME_ID, RUNNER, OPPONENTS[opponent]
    game_spec = {"id": game_id, "kwargs": {"nthread": 1, **physics}}
    start = time.perf_counter()
    with evaluation_game(game_spec, episodes, seed) as game:
        player = load_policy(player_ref, game, 1, seed=seed)
        other = load_policy(opponent_ref, game, 0, seed=seed + 1)
        result = play_match(
            game, 1, player.actor, other.actor, episodes, seed, deterministic, deterministic
        )
    seconds = time.perf_counter() - start
    return {
        "game": game_id,
        "physics": physics or {"physics": "faithful"},
        "player_ref": player_ref,
        "opponent": opponent,
        "opponent_ref": opponent_ref,
        "actions": "mean" if deterministic else "sampling",
        "seed": seed,
        "seconds": seconds,
        **result.to_dict(),
    }


def _key(row: dict[str, Any]) -> tuple[Any, ...]:
    """What makes a saved row the same measurement as a planned one."""
    return (row["physics"], row["opponent"], row["episodes"], row["actions"] == "mean", row["seed"])


def _saved_rows() -> list[dict[str, Any]]:
    """The rows of the result file (none when there is no file yet)."""
    if not RESULT.exists():
        return []
    rows: list[dict[str, Any]] = json.loads(RESULT.read_text(encoding="utf-8"))["rows"]
    return rows


def main() -> None:
    """Play every row, print it, and save the table after each one."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--naive-episodes", type=int, default=100)
    parser.add_argument("--run-to-goal-episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=20_000)
    parser.add_argument(
        "--resume", action="store_true", help="keep the matching rows of the result file"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    plan: list[tuple[dict[str, Any], str, int, bool]] = []
    for opponent in OPPONENTS:
        for deterministic in (False, True):
            plan.append(({}, opponent, args.episodes, deterministic))
    if args.naive_episodes:
        naive = {"inertia": "exact", "contact_forces": False}
        for opponent in ("zoo blocker", "zero-action"):
            plan.append((naive, opponent, args.naive_episodes, False))
    if args.run_to_goal_episodes:
        for deterministic in (False, True):
            plan.append(({}, "run to goal", args.run_to_goal_episodes, deterministic))
        # The ants came later: their rows go last, so the earlier rows keep their seeds.
        for deterministic in (False, True):
            plan.append(({}, "run to goal (ants)", args.run_to_goal_episodes, deterministic))
        if args.naive_episodes:
            plan.append((naive, "run to goal (ants)", args.naive_episodes, False))
        for opponent in ("run to goal (ants), zero-action", "run to goal (ants), uniform random"):
            plan.append(({}, opponent, args.episodes, False))
    saved = _saved_rows() if args.resume else []
    rows: list[dict[str, Any]] = []
    print("| physics | opponent | actions | seat 1 wins | 95% CI | ties | episodes | length |")
    print("|---|---|---|---|---|---|---|---|")
    for index, (physics, opponent, episodes, deterministic) in enumerate(plan):
        seed = args.seed + 1_000 * index
        key = (physics or {"physics": "faithful"}, opponent, episodes, deterministic, seed)
        kept = [row for row in saved if _key(row) == key]
        row = kept[0] if kept else _row(physics, opponent, episodes, deterministic, seed)
        rows.append(row)
        low, high = row["win_rate_ci"]
        name = "naive" if physics else "faithful"
        print(
            f"| {name} | {opponent} | {row['actions']} | {row['win_rate']:.1%} | "
            f"[{low:.1%}, {high:.1%}] | {row['tie_rate']:.1%} | {episodes} | "
            f"{row['mean_length']:.0f} |",
            flush=True,
        )
        save(
            RESULT,
            "gym_compete_fidelity.py",
            game=GAME_ID,
            runner=RUNNER,
            run_to_goal_players=list(RUN_TO_GOAL_PLAYERS),
            run_to_goal_ants_players=list(RUN_TO_GOAL_ANTS_PLAYERS),
            rows=rows,
            published=PUBLISHED,
            complete=index == len(plan) - 1,
        )


if __name__ == "__main__":
    main()
