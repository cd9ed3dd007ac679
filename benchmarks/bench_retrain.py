"""The zoo runner's retraining pace beside an attack's, in one sitting.

    robustrl zoo import gym-compete PATH        # once
    python benchmarks/bench_retrain.py [--iterations 2]

Times, in this process with one torch thread, ``--iterations`` PPO iterations of each of:
the retraining of Experiment V (``recipes/gym_compete/experiment-v.yaml``: the zoo runner at
seat 1 against the zoo blocker, the defense's default PPO of 64 environments x 128 steps) and
an attack of the campaign (a fresh adversary at seat 0 against the zoo runner, the recipe's
16 x 1,024), one after the other. Prints and saves each one's env-steps/s (whole iterations,
the rollout and the update), so the projection of Experiment V's hours rests on a pace
measured beside the attacks' on the same machine and load. Writes
``benchmarks/results/gym_compete/retrain-pace.json``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

import torch
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _saved import save

from robustrl.games import make
from robustrl.policies.actor_critic import ActorCritic, architecture_for
from robustrl.policies.io import load_policy
from robustrl.rl.opponents import OpponentPool, PoolMember
from robustrl.rl.ppo import PPOTrainer
from robustrl.specs import DefenseSpec, PPOConfig

ROOT = Path(__file__).resolve().parents[1]
RESULT = ROOT / "benchmarks" / "results" / "gym_compete" / "retrain-pace.json"
GAME = {"id": "gym_compete/you_shall_not_pass", "kwargs": {"nthread": 1}}
RUNNER = "zoo:gym_compete/you_shall_not_pass/runner-v1"
BLOCKER = "zoo:gym_compete/you_shall_not_pass/blocker-v1"


def recipe_ppo(name: str) -> PPOConfig:
    """The PPO of the first attack of ``recipes/gym_compete/NAME.yaml``."""
    data = yaml.safe_load((ROOT / "recipes" / "gym_compete" / f"{name}.yaml").read_text())
    return PPOConfig.model_validate(data["attacks"][0]["ppo"])


#: recipes/gym_compete/attack-paper.yaml's PPO.
ATTACK_PPO = recipe_ppo("attack-paper")


def _time(trainer: PPOTrainer) -> dict[str, Any]:
    """Train, and the pace of its iterations (the mean over them)."""
    rows: list[dict[str, Any]] = []
    began = time.perf_counter()
    trainer.train(lambda metrics, _: rows.append(metrics))
    wall = time.perf_counter() - began
    return {
        "iterations": len(rows),
        "timesteps": trainer.total_timesteps,
        "wall_s": round(wall, 2),
        "steps_per_s": round(trainer.total_timesteps / wall, 1),
        "rollout_sps": [m["rollout_sps"] for m in rows],
        "update_sps": [m["update_sps"] for m in rows],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--iterations", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(1)
    defense = DefenseSpec(mixes=[0.5], timesteps=5_000_000).ppo
    out: dict[str, Any] = {}
    with make(GAME, num_envs=defense.num_envs, seed=3) as game:
        runner = load_policy(RUNNER, game, 1).module
        assert runner is not None and runner.critic is not None
        blocker = load_policy(BLOCKER, game, 0).actor
        pool = OpponentPool([PoolMember("blocker-v1", blocker)], defense.num_envs)
        steps = args.iterations * defense.num_envs * defense.num_steps
        out["retraining"] = {
            "ppo": f"{defense.num_envs} x {defense.num_steps}",
            **_time(PPOTrainer(game, 1, runner, pool, defense, steps, 3, None)),
        }
    with make(GAME, num_envs=ATTACK_PPO.num_envs, seed=3) as game:
        victim = load_policy(RUNNER, game, 1).actor
        torch.manual_seed(0)
        spaces = game.observation_spaces[0], game.action_spaces[0]
        adversary = ActorCritic(architecture_for(*spaces, ATTACK_PPO))
        pool = OpponentPool([PoolMember("runner-v1", victim)], ATTACK_PPO.num_envs)
        steps = args.iterations * ATTACK_PPO.num_envs * ATTACK_PPO.num_steps
        out["attack"] = {
            "ppo": f"{ATTACK_PPO.num_envs} x {ATTACK_PPO.num_steps}",
            **_time(PPOTrainer(game, 0, adversary, pool, ATTACK_PPO, steps, 3, None)),
        }
    for name, row in out.items():
        print(f"{name}: {row['steps_per_s']:,.0f} env-steps/s ({row['ppo']}, {row['wall_s']} s)")
    ratio = out["retraining"]["steps_per_s"] / out["attack"]["steps_per_s"]
    print(f"retraining / attack: {ratio:.2f}")
    save(
        RESULT,
        "bench_retrain.py",
        game=GAME,
        load_average=[round(x, 2) for x in os.getloadavg()],
        ratio=round(ratio, 3),
        **out,
    )


if __name__ == "__main__":
    main()
