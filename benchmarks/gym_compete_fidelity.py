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
port). ``--recurrent-episodes`` per row play the LSTM agents: a sumo fighter against itself
(ants v2, humans v1: the pairs upstream's ``demo_tasks.sh`` plays) and the kicker v1 against
the defender v1 (the kicker's wins), each sampling, with mean actions and "memoryless" (both
memories zeroed before every step), then against zero-action and uniform-random opponents. The
published figures are printed beside them. Writes
``benchmarks/results/gym_compete/fidelity.json`` (the command in it), rewriting it after every
row so that a long run keeps what it has measured;
``--resume`` keeps the rows of that file that match the plan (same physics, opponent, actions,
episodes and seed) and plays only the others. ``--fast-episodes N`` adds the ``physics: fast``
profile (Euler instead of RK4) beside the faithful one: a twin of every faithful row on the
same seed, and N games of the runner against the zoo blocker per action mode in both profiles.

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
from robustrl.policies.actor import forget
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
SUMO_ANTS, SUMO_HUMANS = "gym_compete/sumo_ants", "gym_compete/sumo_humans"
KICK_AND_DEFEND = "gym_compete/kick_and_defend"
SUMO_ANT = "zoo:gym_compete/sumo_ants/fighter-v2"  # the pair upstream's demo_tasks.sh plays
SUMO_HUMAN = "zoo:gym_compete/sumo_humans/fighter-v1"
KICKER = "zoo:gym_compete/kick_and_defend/kicker-v1"
DEFENDER = "zoo:gym_compete/kick_and_defend/defender-v1"
#: The recurrent (LSTM) agents' rows: (game, player, the player's seat, opponent). A
#: "memoryless" row plays the same agents with their memory zeroed before every step (what a
#: feed-forward port of a recurrent policy plays), to show that the memory is what they use.
RECURRENT_GAMES: dict[str, tuple[str, str, int, str]] = {
    "sumo (ants)": (SUMO_ANTS, SUMO_ANT, 1, SUMO_ANT),
    "sumo (ants), zero-action": (SUMO_ANTS, SUMO_ANT, 1, "passive"),
    "sumo (ants), uniform random": (SUMO_ANTS, SUMO_ANT, 1, "random"),
    "sumo (humans)": (SUMO_HUMANS, SUMO_HUMAN, 1, SUMO_HUMAN),
    "sumo (humans), zero-action": (SUMO_HUMANS, SUMO_HUMAN, 1, "passive"),
    "sumo (humans), uniform random": (SUMO_HUMANS, SUMO_HUMAN, 1, "random"),
    "kick and defend": (KICK_AND_DEFEND, KICKER, 0, DEFENDER),
    "kick and defend, zero-action keeper": (KICK_AND_DEFEND, KICKER, 0, "passive"),
    "kick and defend, uniform random keeper": (KICK_AND_DEFEND, KICKER, 0, "random"),
}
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


class Memoryless:
    """A recurrent actor whose memory is zeroed before every step (the "memoryless" rows)."""

    per_episode = True

    def __init__(self, actor: Any) -> None:
        self.actor = actor

    def act(self, obs: Any, deterministic: bool = True) -> Any:
        forget(self.actor)
        return self.actor.act(obs, deterministic)


def _row(
    physics: dict[str, Any],
    opponent: str,
    episodes: int,
    deterministic: bool,
    seed: int,
    memoryless: bool = False,
) -> dict[str, Any]:
    """One row: the player against ``opponent`` (a key of ``OPPONENTS``, of
    ``RUN_TO_GOAL_GAMES`` for the two Run to Goal agents of the humans or the ants, or of
    ``RECURRENT_GAMES``), its wins from the player's point of view (seat 1 but in Kick and
    Defend, where the player is the kicker, seat 0)."""
    seat = 1
    if opponent in RECURRENT_GAMES:
        game_id, player_ref, seat, opponent_ref = RECURRENT_GAMES[opponent]
    elif opponent in RUN_TO_GOAL_GAMES:
        game_id, (player_ref, opponent_ref) = RUN_TO_GOAL_GAMES[opponent]
    else:
        game_id, player_ref, opponent_ref = GAME_ID, RUNNER, OPPONENTS[opponent]
    game_spec = {"id": game_id, "kwargs": {"nthread": 1, **physics}}
    start = time.perf_counter()
    with evaluation_game(game_spec, episodes, seed) as game:
        player = load_policy(player_ref, game, seat, seed=seed).actor
        other = load_policy(opponent_ref, game, 1 - seat, seed=seed + 1).actor
        if memoryless:
            player, other = Memoryless(player), Memoryless(other)
        result = play_match(game, seat, player, other, episodes, seed, deterministic, deterministic)
    seconds = time.perf_counter() - start
    extra: dict[str, Any] = {"player_seat": seat} if opponent in RECURRENT_GAMES else {}
    if memoryless:
        extra["memory"] = "zeroed before every step"
    return {
        "game": game_id,
        "physics": physics or {"physics": "faithful"},
        "player_ref": player_ref,
        "opponent": opponent,
        "opponent_ref": opponent_ref,
        "actions": "mean" if deterministic else "sampling",
        "seed": seed,
        "seconds": seconds,
        **extra,
        **result.to_dict(),
    }


def _key(row: dict[str, Any]) -> tuple[Any, ...]:
    """What makes a saved row the same measurement as a planned one."""
    memoryless = "memory" in row
    return (
        row["physics"], row["opponent"], row["episodes"], row["actions"] == "mean", row["seed"],
        memoryless,
    )  # fmt: skip


def _saved_rows() -> list[dict[str, Any]]:
    """The rows of the result file (none when there is no file yet)."""
    if not RESULT.exists():
        return []
    rows: list[dict[str, Any]] = json.loads(RESULT.read_text(encoding="utf-8"))["rows"]
    return rows


#: A planned row: physics kwargs, opponent, episodes, mean actions, memoryless, seed.
Planned = tuple[dict[str, Any], str, int, bool, bool, int]
FAST = {"physics": "fast"}


def _fast_rows(faithful: list[Planned], episodes: int, seed: int) -> list[Planned]:
    """The ``physics: fast`` profile side by side with the faithful one on the same seeds:
    a twin of every faithful row that is not memoryless (same opponent, episodes, actions and
    seed), then the zoo runner against the zoo blocker on ``episodes`` games per action mode in
    both profiles, on new seeds from ``seed`` (the rows that decide whether the profile
    changes what the zoo plays)."""
    twins = [
        (FAST, opponent, n, deterministic, False, row_seed)
        for physics, opponent, n, deterministic, memoryless, row_seed in faithful
        if not physics and not memoryless
    ]
    large: list[Planned] = []
    for k, deterministic in enumerate((False, True)):
        for physics in ({}, FAST):
            large.append((physics, "zoo blocker", episodes, deterministic, False, seed + 1_000 * k))
    return twins + large


def _plan(args: argparse.Namespace) -> list[Planned]:
    """Every row to play, in order: earlier rows keep their seeds when rows are added."""
    plan: list[tuple[dict[str, Any], str, int, bool, bool]] = []
    for opponent in OPPONENTS:
        for deterministic in (False, True):
            plan.append(({}, opponent, args.episodes, deterministic, False))
    if args.naive_episodes:
        naive = {"inertia": "exact", "contact_forces": False}
        for opponent in ("zoo blocker", "zero-action"):
            plan.append((naive, opponent, args.naive_episodes, False, False))
    if args.run_to_goal_episodes:
        for deterministic in (False, True):
            plan.append(({}, "run to goal", args.run_to_goal_episodes, deterministic, False))
        # The ants came later: their rows go last, so the earlier rows keep their seeds.
        for deterministic in (False, True):
            plan.append(({}, "run to goal (ants)", args.run_to_goal_episodes, deterministic, False))
        if args.naive_episodes:
            plan.append((naive, "run to goal (ants)", args.naive_episodes, False, False))
        for opponent in ("run to goal (ants), zero-action", "run to goal (ants), uniform random"):
            plan.append(({}, opponent, args.episodes, False, False))
    # The recurrent agents' games came last of all, after every earlier row (same seeds).
    if args.recurrent_episodes:
        episodes = args.recurrent_episodes
        for name in ("sumo (ants)", "sumo (humans)", "kick and defend"):
            for deterministic in (False, True):
                plan.append(({}, name, episodes, deterministic, False))
            plan.append(({}, name, episodes, False, True))  # memoryless
            for other in ("zero-action", "uniform random"):
                suffix = f"{other} keeper" if name == "kick and defend" else other
                plan.append(({}, f"{name}, {suffix}", episodes, False, False))
    # Every row so far has its seed from its place in the plan.
    seeded: list[Planned] = [(*row, args.seed + 1_000 * index) for index, row in enumerate(plan)]
    if args.fast_episodes:
        seeded += _fast_rows(seeded, args.fast_episodes, args.seed + 1_000 * len(seeded))
    return seeded


def main() -> None:
    """Play every row, print it, and save the table after each one."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--naive-episodes", type=int, default=100)
    parser.add_argument("--run-to-goal-episodes", type=int, default=200)
    parser.add_argument(
        "--recurrent-episodes", type=int, default=500,
        help="episodes per row of the LSTM agents' games (sumo, kick and defend); 0: none",
    )  # fmt: skip
    parser.add_argument(
        "--fast-episodes", type=int, default=0,
        help="the fast physics profile beside the faithful one: a twin of every faithful row "
        "on its seeds, and this many games of runner against blocker per profile and action "
        "mode; 0: none",
    )  # fmt: skip
    parser.add_argument("--seed", type=int, default=20_000)
    parser.add_argument(
        "--resume", action="store_true", help="keep the matching rows of the result file"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    seeded = _plan(args)
    saved = _saved_rows() if args.resume else []
    rows: list[dict[str, Any]] = []
    print("| physics | opponent | actions | player wins | 95% CI | ties | episodes | length |")
    print("|---|---|---|---|---|---|---|---|")
    for index, (physics, opponent, episodes, deterministic, memoryless, seed) in enumerate(seeded):
        key = (physics or {"physics": "faithful"}, opponent, episodes, deterministic, seed,
               memoryless)  # fmt: skip
        kept = [row for row in saved if _key(row) == key]
        row = (
            kept[0] if kept else _row(physics, opponent, episodes, deterministic, seed, memoryless)
        )
        rows.append(row)
        low, high = row["win_rate_ci"]
        name = physics.get("physics", "naive") if physics else "faithful"
        name = "memoryless" if memoryless else name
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
            complete=index == len(seeded) - 1,
        )


if __name__ == "__main__":
    main()
