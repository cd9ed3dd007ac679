"""Pong throughput: env-steps/s of the batched numpy game at several batch sizes, one core.

    python benchmarks/bench_pong.py [--sizes 1 64 1024 4096] [--seconds 2]

Actions are random, drawn before timing so that only the game is measured.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from robustrl.games import make


def measure(num_envs: int, seconds: float, seed: int = 0) -> float:
    """Env-steps per second of pong with ``num_envs`` environments over about ``seconds``."""
    game = make("pong", num_envs=num_envs, seed=seed)
    rng = np.random.default_rng(seed)
    actions = [rng.uniform(-1, 1, (num_envs, 2)).astype(np.float32) for _ in range(16)]
    for i in range(20):  # warm-up
        game.step(actions[i % 16], actions[(i + 5) % 16])
    steps, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        for i in range(20):
            game.step(actions[i % 16], actions[(i + 5) % 16])
        steps += 20
    return steps * num_envs / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 4096])
    parser.add_argument("--seconds", type=float, default=2.0)
    args = parser.parse_args()
    print(f"pong, numpy {np.__version__}, cpu count {os.cpu_count()}")
    print(f"{'num_envs':>9}  {'env-steps/s':>14}")
    for size in args.sizes:
        print(f"{size:>9}  {measure(size, args.seconds):>14,.0f}")


if __name__ == "__main__":
    main()
