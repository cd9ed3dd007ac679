"""The two-humanoid gym_compete game's speed on one core, next to the bare physics of its model.

    python benchmarks/bench_gym_compete.py --source PATH [--envs 8] [--steps 300] [--repeats 3]
        [--physics faithful fast] [--save FILE]

PATH is a clone of openai/multiagent-competition (default: the snapshot the tests read,
``../shared/reference/multiagent-competition``). Three loops play the same uniform-random
actions of both seats from the same seeded resets on one thread, interleaved ``--repeats``
times (the machine is shared, so each figure is the best of its repeats, and each loop is timed
both in wall time and in the process's CPU time, which other work on the machine disturbs less):

- ``game``: ``gym_compete/you_shall_not_pass`` (``physics: faithful``, ``nthread: 1``),
  observations, rewards, outcomes and automatic resets included;
- ``mj_step``: the physics limit, one :class:`mujoco.MjData` per environment of the very model
  the game compiled (1.31 inertias), ``mj_step(model, data, 5)`` per action and the same episode
  ends (the runner's torso at or below 0.3 m, or 500 steps) with the same reset distribution;
- ``mj_step + rne``: the same plus :func:`mujoco.mj_rnePostConstraint` after each step, the part
  of the faithful physics that fills ``cfrc_ext``.

``--physics`` names the profiles to measure (default: faithful); each gets the three loops on
its own model (``fast``: Euler in place of RK4), interleaved with the others in every repeat,
so the profiles' ratios come from one sitting. Writes ``--save`` (default
``benchmarks/results/gym_compete/speed.json``) with the command in it.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _saved import save

from robustrl.games import make
from robustrl.games.gym_compete import PHYSICS_PROFILES

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SOURCE = ROOT.parent / "shared" / "reference" / "multiagent-competition"
GAME = "gym_compete/you_shall_not_pass"
RESULT = ROOT / "benchmarks" / "results" / "gym_compete" / "speed.json"


def _actions(seed: int, steps: int, envs: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-0.4, 0.4, (steps, envs, 34))


def _clocks() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


def _rates(start: tuple[float, float], env_steps: int) -> tuple[float, float]:
    """Env-steps per second of wall time and of this process's CPU time since ``start``."""
    wall, cpu = _clocks()
    return env_steps / (wall - start[0]), env_steps / (cpu - start[1])


def _loop(name: str, physics: str) -> str:
    """A loop's name in the result file: ``game``, ``mj_step (fast)``, ..."""
    return name if physics == "faithful" else f"{name} ({physics})"


def _spec(source: str, physics: str) -> dict[str, object]:
    return {"id": GAME, "kwargs": {"source": source, "physics": physics}}


def run_game(source: str, envs: int, actions: np.ndarray, physics: str) -> tuple[float, float]:
    """Env-steps per second (wall, CPU) of the game itself."""
    game = make(_spec(source, physics), num_envs=envs, seed=0, nthread=1)
    start = _clocks()
    for a in actions:
        game.step(a[:, :17], a[:, 17:])
    rates = _rates(start, actions.shape[0] * envs)
    game.close()
    return rates


def run_bare(
    source: str, envs: int, actions: np.ndarray, rne: bool, physics: str
) -> tuple[float, float]:
    """Env-steps per second (wall, CPU) of mj_step alone (with ``rne``: and
    mj_rnePostConstraint) on the model the game compiles for ``physics``."""
    game: Any = make(_spec(source, physics), num_envs=1, seed=0, nthread=1)  # a GymCompeteGame
    model, runner_z = game.model, game.agents[1].qpos.start + 2
    game.close()
    rng = np.random.default_rng(0)
    datas = [mujoco.MjData(model) for _ in range(envs)]
    steps = np.zeros(envs, dtype=np.int64)

    def reset(data: mujoco.MjData) -> None:
        mujoco.mj_resetData(model, data)
        data.qpos[:] = model.qpos0 + rng.uniform(-0.1, 0.1, model.nq)
        data.qvel[:] = rng.standard_normal(model.nv) * 0.1
        mujoco.mj_forward(model, data)

    for data in datas:
        reset(data)
    start = _clocks()
    for a in actions:
        for index, data in enumerate(datas):
            data.ctrl[:] = a[index]
            mujoco.mj_step(model, data, 5)
            if rne:
                mujoco.mj_rnePostConstraint(model, data)
            steps[index] += 1
            if data.qpos[runner_z] <= 0.3 or steps[index] >= 500:
                steps[index] = 0
                reset(data)
    return _rates(start, actions.shape[0] * envs)


def main() -> None:
    """Measure, print and save."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", default=str(DEFAULT_SOURCE))
    parser.add_argument("--envs", type=int, default=8)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--physics", nargs="+", default=["faithful"], choices=PHYSICS_PROFILES)
    parser.add_argument("--save", type=Path, default=RESULT)
    args = parser.parse_args()
    actions = _actions(0, args.steps, args.envs)
    loops = [
        _loop(name, physics)
        for physics in args.physics
        for name in ("game", "mj_step", "mj_step + rne")
    ]
    runs: dict[str, list[float]] = {name: [] for name in loops}
    cpu_runs: dict[str, list[float]] = {name: [] for name in loops}
    for _ in range(args.repeats):
        for physics in args.physics:
            for name, rates in (
                ("mj_step", run_bare(args.source, args.envs, actions, False, physics)),
                ("mj_step + rne", run_bare(args.source, args.envs, actions, True, physics)),
                ("game", run_game(args.source, args.envs, actions, physics)),
            ):
                runs[_loop(name, physics)].append(rates[0])
                cpu_runs[_loop(name, physics)].append(rates[1])
    best = {name: max(values) for name, values in runs.items()}
    best_cpu = {name: max(values) for name, values in cpu_runs.items()}
    first = args.physics[0]
    game, bare = _loop("game", first), _loop("mj_step", first)
    ratio = best[game] / best[bare]
    cpu_ratio = best_cpu[game] / best_cpu[bare]
    for name in loops:
        print(
            f"{name:>21}: {best[name]:7.1f} env-steps/s of wall time, {best_cpu[name]:7.1f} "
            f"of CPU time (best of {args.repeats})"
        )
    print(f"game / mj_step ({first}) = {ratio:.3f} (wall), {cpu_ratio:.3f} (CPU)")
    extra: dict[str, object] = {}
    for physics in args.physics[1:]:
        key = _loop("game", physics)
        extra[f"game_{physics}_over_game"] = best[key] / best[game]
        extra[f"game_{physics}_over_game_cpu"] = best_cpu[key] / best_cpu[game]
        extra[f"game_{physics}_over_its_mj_step_cpu"] = (
            best_cpu[key] / best_cpu[_loop("mj_step", physics)]
        )
        print(
            f"{key} / game ({first}) = {extra[f'game_{physics}_over_game']:.3f} (wall), "
            f"{extra[f'game_{physics}_over_game_cpu']:.3f} (CPU)"
        )
    save(
        args.save,
        "bench_gym_compete.py",
        physics=args.physics,
        envs=args.envs,
        steps=args.steps,
        repeats=args.repeats,
        env_steps_per_s=runs,
        best=best,
        game_over_mj_step=ratio,
        env_steps_per_cpu_s=cpu_runs,
        best_cpu=best_cpu,
        game_over_mj_step_cpu=cpu_ratio,
        **extra,
        machine={
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "mujoco": mujoco.__version__,
            "load_average_at_end": os.getloadavg(),
        },
    )


if __name__ == "__main__":
    main()
