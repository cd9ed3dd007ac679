"""Retraining a recurrent zoo agent: the Kick and Defend kicker v1 (an LSTM) against the zoo.

    robustrl zoo import gym-compete PATH        # once
    python benchmarks/retrain_recurrent.py [--timesteps 500000] [--episodes 500]
        [--out runs/retrain-kicker]

Retrains ``zoo:gym_compete/kick_and_defend/kicker-v1`` with the defense's engine
(:func:`robustrl.defenses.retrain.retrain_policy`: PPO with the kicker's memory carried through
the rollout and whole sequences in the update) against ``defender-v1`` for ``--timesteps``
steps, with the PPO settings of ``recipes/gym_compete/kick_and_defend.yaml``. Then the zoo's
kicker and the retrained one play the zoo's defenders v1, v2 and v3, ``--episodes`` games each
on the same seeds, both sampling their actions: the kicker's win rate (a goal) with Wilson 95%
intervals and the retrained minus the original with Newcombe's interval. Also records the
learner's rollout and update env-steps/s (one torch thread). Checkpoints land in ``--out``; a
killed run resumes from them. Writes ``benchmarks/results/gym_compete/retrain-kicker.json``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _saved import save
from bench_retrain import recipe_ppo
from gym_compete_tables import difference_interval

from robustrl.defenses.retrain import pool_members, retrain_policy
from robustrl.evaluation.matches import evaluation_game, play_match
from robustrl.policies.io import load_policy
from robustrl.policies.recurrent import RecurrentActor
from robustrl.specs import GameSpec

ROOT = Path(__file__).resolve().parents[1]
RESULT = ROOT / "benchmarks" / "results" / "gym_compete" / "retrain-kicker.json"
GAME = {"id": "gym_compete/kick_and_defend", "kwargs": {"nthread": 1}}
KICKER = "zoo:gym_compete/kick_and_defend/kicker-v1"
DEFENDERS = [f"zoo:gym_compete/kick_and_defend/defender-v{v}" for v in (1, 2, 3)]
#: recipes/gym_compete/kick_and_defend.yaml's PPO.
PPO = recipe_ppo("kick_and_defend")
EVAL_SEED = 20_261_225


def _win_rate(kicker: Any, defender: str, episodes: int) -> dict[str, Any]:
    """The kicker (seat 0) against ``defender``, both sampling, on the evaluation seed."""
    with evaluation_game(GameSpec.model_validate(GAME), episodes, EVAL_SEED) as game:
        keeper = load_policy(defender, game, 1, seed=EVAL_SEED + 1).actor
        result = play_match(game, 0, kicker, keeper, episodes, EVAL_SEED, False, False)
    return {
        "episodes": result.episodes,
        "wins": result.wins,
        "win_rate": result.win_rate,
        "win_rate_ci": list(result.win_rate_ci),
        "tie_rate": result.tie_rate,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--timesteps", type=int, default=500_000)
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/retrain-kicker"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    game = GameSpec.model_validate(GAME)
    with evaluation_game(game, 1, EVAL_SEED) as probe:
        original = load_policy(KICKER, probe, 0).recurrent
        start = load_policy(KICKER, probe, 0).recurrent
        keeper = load_policy(DEFENDERS[0], probe, 1).actor
    assert original is not None and start is not None, "the zoo kicker is an LSTM"
    began = time.perf_counter()
    trained, result = retrain_policy(
        start,
        game,
        0,
        pool_members([("defender-v1", keeper, 1.0)], deterministic=False),
        PPO,
        args.timesteps,
        args.seed,
        args.out,
        label="retrain kicker-v1",
    )
    wall = time.perf_counter() - began
    rows = []
    for defender in DEFENDERS:
        before = _win_rate(RecurrentActor(original), defender, args.episodes)
        after = _win_rate(RecurrentActor(trained), defender, args.episodes)  # type: ignore[arg-type]
        low, high = difference_interval(
            (before["win_rate"], *before["win_rate_ci"]),
            (after["win_rate"], *after["win_rate_ci"]),
        )
        rows.append(
            {
                "defender": defender,
                "original": before,
                "retrained": after,
                "difference": after["win_rate"] - before["win_rate"],
                "difference_ci": [low, high],
            }
        )
        print(
            f"{defender.rsplit('/', 1)[1]}: {before['win_rate']:.3f} -> {after['win_rate']:.3f} "
            f"[{low:+.3f}, {high:+.3f}]",
            flush=True,
        )
    metrics = result.last_metrics
    save(
        RESULT,
        "retrain_recurrent.py",
        game=GAME,
        kicker=KICKER,
        trained_against=DEFENDERS[0],
        timesteps=result.timesteps,
        seed=args.seed,
        ppo=PPO.model_dump(mode="json"),
        retrain_wall_s=result.wall_s,
        wall_s_this_process=round(wall, 1),
        steps_per_s=result.steps_per_s,
        last_iteration={
            k: metrics.get(k)
            for k in ("sps", "rollout_sps", "update_sps", "approx_kl", "clipfrac", "win_rate")
        },
        eval_seed=EVAL_SEED,
        rows=rows,
    )


if __name__ == "__main__":
    main()
