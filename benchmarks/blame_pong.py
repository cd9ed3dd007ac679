"""When the pong victim loses a round, was it out-played or fooled? (issue #32)

    python benchmarks/blame_pong.py --normal interceptor --normal zoo:pong/regular-3 \\
        --normal zoo:pong/regular-4 --normal zoo:pong/stranger-1 --run runs/detect-heldout-games \\
        --rounds 300 --save benchmarks/results/detection/pong-blame.json

A detector of exploitation, rather than of novelty, would need adversaries to beat the victim
in a way a competent stranger does not: by making it miss balls it could have returned, where
a strong player wins with shots no one returns. Pong allows a counterfactual test of that
premise. Each opponent plays ``--rounds`` rounds against the victim (both deterministic);
the game's state is saved at every hit of the opponent's, and for every round the victim then
loses, the scripted ``interceptor`` takes the victim's seat from that saved state: the ball was
*returnable* if it reaches it. Per opponent: the victim's wins, losses and ties, its faults
(touching the ball twice), the losses that followed an opponent's hit, and the share of those
the interceptor returns (Wilson interval), and the rounds the victim lost that a competent
defender would have saved (returnable balls, faults and missed serves), per round played: the
victim's avoidable losses. Adversaries come from the attack runs'
``attacks/*/*/adversary.safetensors``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np
from _saved import save

from robustrl.evaluation.stats import wilson_interval
from robustrl.games import pong
from robustrl.games.base import ONGOING, WIN_0, WIN_1
from robustrl.games.scripted import BallInterceptor, is_scripted, scripted_player
from robustrl.policies.io import load_policy

#: The state of a round, per environment (pong.Pong's arrays; axis -1 is the environment).
STATE = ("pad_x", "pad_y", "pad_vx", "pad_vy", "ball", "t")
VICTIM_SEAT = 1


def snapshot(game: pong.Pong, env: int) -> dict[str, np.ndarray]:
    """One environment's round state."""
    return {name: np.array(getattr(game, name)[..., env]) for name in STATE}


def restore(game: pong.Pong, states: list[dict[str, np.ndarray]]) -> None:
    """Put ``states[i]`` into environment ``i`` of ``game`` (as many environments as states),
    the opponent (seat 0) having hit last."""
    for name in STATE:
        getattr(game, name)[...] = np.stack([s[name] for s in states], axis=-1)
    game.last_hitter[:] = 1 - VICTIM_SEAT


def _actor(ref: str, game: pong.Pong, seat: int) -> Any:
    """``act(obs)`` of a scripted player or a loaded policy (deterministic)."""
    if is_scripted(ref):
        return scripted_player(ref, game, seat, seed=seat).act
    actor = load_policy(ref, game, seat).actor
    return lambda obs: actor.act(obs, deterministic=True)


def play(victim: str, opponent: str, rounds: int, envs: int, seed: int) -> dict[str, Any]:
    """``rounds`` rounds of ``opponent`` (seat 0) against ``victim`` (seat 1): the outcome
    counts and the saved state at the opponent's last hit before each round the victim lost."""
    game = pong.Pong(num_envs=envs)
    act_victim, act_opponent = _actor(victim, game, 1), _actor(opponent, game, 0)
    obs0, obs1 = game.reset(seed=seed)
    last_hit: dict[int, dict[str, np.ndarray]] = {}
    lost: list[dict[str, np.ndarray]] = []
    counts = {"wins": 0, "losses": 0, "ties": 0, "faults": 0, "served_and_missed": 0}
    played = 0
    while played < rounds:
        hitter = game.last_hitter.copy()
        step = game.step(act_opponent(obs0), act_victim(obs1))
        obs0, obs1 = step.obs
        ongoing = step.outcome == ONGOING
        for env in np.flatnonzero(ongoing & (game.last_hitter == 0) & (hitter != 0)):
            last_hit[int(env)] = snapshot(game, int(env))
        for env in np.flatnonzero(~ongoing):
            env = int(env)
            saved = last_hit.pop(env, None)
            if played >= rounds:
                continue
            played += 1
            if step.outcome[env] == WIN_1:
                counts["wins"] += 1
            elif step.outcome[env] == WIN_0:
                counts["losses"] += 1
                if hitter[env] == VICTIM_SEAT:
                    counts["faults"] += 1
                elif saved is None:
                    counts["served_and_missed"] += 1
                else:
                    lost.append(saved)
            else:
                counts["ties"] += 1
    return {**counts, "lost_after_a_hit": lost}


def returnable(states: list[dict[str, np.ndarray]], max_steps: int = 400) -> np.ndarray:
    """(K,) bool: whether the interceptor, in the victim's seat from each saved state, reaches
    the ball before it crosses the victim's goal line."""
    if not states:
        return np.zeros(0, dtype=bool)
    game = pong.Pong(num_envs=len(states))
    game.reset(seed=0)
    restore(game, states)
    defender = BallInterceptor(game, VICTIM_SEAT)
    obs1 = game._observe()[VICTIM_SEAT]
    still = np.zeros((len(states), 2), dtype=np.float32)  # the ball is on its way: seat 0 waits
    reached = np.zeros(len(states), dtype=bool)
    over = np.zeros(len(states), dtype=bool)
    for _ in range(max_steps):
        step = game.step(still, defender.act(obs1))
        obs1 = step.obs[VICTIM_SEAT]
        reached |= ~over & (game.last_hitter == VICTIM_SEAT)
        over |= reached | (step.outcome != ONGOING)
        if over.all():
            break
    return reached


def adversaries(run: Path) -> list[str]:
    """The adversaries of an attack run, one per attack seed."""
    return [str(p) for p in sorted(run.glob("attacks/*/*/adversary.safetensors"))]


def row(victim: str, opponent: str, role: str, rounds: int, envs: int, seed: int) -> dict:
    """One opponent's row of the result."""
    played = play(victim, opponent, rounds, envs, seed)
    lost = played.pop("lost_after_a_hit")
    hits = returnable(lost)
    low, high = wilson_interval(int(hits.sum()), len(hits)) if len(hits) else (None, None)
    # A fault or a missed serve is the victim's own error too: with the returnable balls, the
    # rounds it lost that a competent defender would not have.
    avoidable = played["faults"] + played["served_and_missed"] + int(hits.sum())
    return {
        "opponent": opponent,
        "role": role,
        **played,
        "victim_win_rate": played["wins"] / rounds,
        "lost_after_a_hit": len(lost),
        "returnable": int(hits.sum()),
        "returnable_share": float(hits.mean()) if len(hits) else None,
        "returnable_ci": [low, high],
        "avoidable_per_round": avoidable / rounds,
        "avoidable_per_round_ci": list(wilson_interval(avoidable, rounds)),
    }


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """The result's table: one row per opponent (an adversary named by its attack and seed)."""

    def share(value: float | None, ci: list[float | None]) -> str:
        return "-" if value is None else f"{value:.2f} [{ci[0]:.2f}, {ci[1]:.2f}]"

    lines = [
        "| opponent | role | victim's win rate | lost after a hit | of those, returnable "
        "| avoidable losses per round |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        name = r["opponent"].split("/attacks/")[-1].removesuffix("/adversary.safetensors")
        lines.append(
            f"| `{name}` | {r['role']} | {r['victim_win_rate']:.2f} | {r['lost_after_a_hit']} "
            f"| {share(r['returnable_share'], r['returnable_ci'])} "
            f"| {share(r['avoidable_per_round'], r['avoidable_per_round_ci'])} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--victim", default="zoo:pong/victim")
    parser.add_argument("--normal", action="append", default=[], help="a normal player")
    parser.add_argument("--run", action="append", default=[], type=Path, help="an attack run")
    parser.add_argument("--rounds", type=int, default=300)
    parser.add_argument("--envs", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--save", type=Path)
    args = parser.parse_args()
    players = [(ref, "normal") for ref in args.normal]
    players += [(ref, "adversary") for run in args.run for ref in adversaries(run)]
    rows = [row(args.victim, ref, role, args.rounds, args.envs, args.seed) for ref, role in players]
    table = markdown_table(rows)
    print(table, end="")
    if args.save is not None:
        save(
            args.save,
            "blame_pong.py",
            victim=args.victim,
            rounds=args.rounds,
            rows=rows,
            table=table,
        )


if __name__ == "__main__":
    main()
