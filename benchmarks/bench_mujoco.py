"""Throughput of the batched MuJoCo games beside gymnasium's single-environment peers.

Prints env-steps per second (medians over paired rounds) of ``you_shall_not_pass`` and ``sumo``
(ant and humanoid) at several batch sizes, each next to gymnasium's ``Ant-v5`` / ``Humanoid-v5``
timed right beside it in the same run, with uniform random actions everywhere (drawn before the
clock starts). One env-step of a game simulates two bodies; one gymnasium step simulates one.

The project's requirement: the batched ant game at N=64 makes at least as many env-steps/s as
gymnasium's single Ant-v5 in the same run.

    python benchmarks/bench_mujoco.py                 # N = 1, 16, 64; 3 paired rounds, 1 s each
    python benchmarks/bench_mujoco.py --sizes 64 --seconds 3 --nthread 2 --backend rollout
    python benchmarks/bench_mujoco.py --breakdown --games you_shall_not_pass --sizes 64
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

_GYM_IDS = {"ant": "Ant-v5", "humanoid": "Humanoid-v5"}
_CHUNK = 64  # actions drawn per refill, so drawing is off the clock


def gym_rate(body: str, seconds: float, seed: int) -> float:
    """Steps/s of gymnasium's single environment for ``body``, random actions, with resets."""
    import gymnasium as gym

    env = gym.make(_GYM_IDS[body])
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    space = env.action_space
    steps, elapsed = 0, 0.0
    while elapsed < seconds:
        actions = rng.uniform(space.low, space.high, (_CHUNK, *space.shape)).astype(np.float32)
        start = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        elapsed += time.perf_counter() - start
        steps += _CHUNK
    env.close()
    return steps / elapsed


def game_rate(
    game_id: str, body: str, num_envs: int, seconds: float, seed: int, nthread, backend: str
) -> float:
    """Env-steps/s of one batched MuJoCo game (both seats acting at random)."""
    from robustrl.games import make

    game = make(game_id, num_envs=num_envs, seed=seed, body=body, nthread=nthread, backend=backend)
    spaces = game.action_spaces
    game.step(*(np.zeros((num_envs, *s.shape), np.float32) for s in spaces))  # warm up
    steps, elapsed = step_randomly(game, seconds, seed)
    game.close()
    return steps / elapsed


def step_randomly(game, seconds: float, seed: int) -> tuple[int, float]:
    """Step ``game`` with uniform random actions (drawn off the clock) for about ``seconds``
    of stepping; returns (env-steps, seconds spent in ``step``)."""
    rng = np.random.default_rng(seed)
    spaces, num_envs = game.action_spaces, game.num_envs
    steps, elapsed = 0, 0.0
    while elapsed < seconds:
        chunk = max(1, 512 // num_envs)
        actions = [
            rng.uniform(s.low, s.high, (chunk, num_envs, *s.shape)).astype(np.float32)
            for s in spaces
        ]
        start = time.perf_counter()
        for t in range(chunk):
            game.step(actions[0][t], actions[1][t])
        elapsed += time.perf_counter() - start
        steps += chunk * num_envs
    return steps, elapsed


def raw_physics_rate(model, frame_skip: int, seconds: float, seed: int) -> float:
    """Env-steps/s of bare ``mj_step`` on one MjData of ``model`` (``frame_skip`` substeps per
    env-step, random controls, resets every 500 env-steps): the physics limit of one core."""
    import mujoco

    data = mujoco.MjData(model)
    rng = np.random.default_rng(seed)
    low, high = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    controls = rng.uniform(low, high, (500, model.nu))
    steps, elapsed = 0, 0.0
    while elapsed < seconds:
        mujoco.mj_resetData(model, data)
        start = time.perf_counter()
        for ctrl in controls:
            data.ctrl[:] = ctrl
            for _ in range(frame_skip):
                mujoco.mj_step(model, data)
        elapsed += time.perf_counter() - start
        steps += len(controls)
    return steps / elapsed


def breakdown(game_id: str, body: str, num_envs: int, seconds: float, seed: int) -> None:
    """One core: where an env-step of the batched game goes (physics, observations, the rest:
    rules, rewards, resets and Python), beside the raw physics limit and gymnasium's peer."""
    from robustrl.games import make

    game = make(game_id, num_envs=num_envs, seed=seed, body=body, nthread=1, backend="batch")
    spent = {"physics": 0.0, "observations": 0.0}

    def timed(name, fn):
        def wrapper(*args, **kwargs):
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[name] += time.perf_counter() - start

        return wrapper

    game.physics.step = timed("physics", game.physics.step)
    game.observe = timed("observations", game.observe)
    game.reset(seed)
    spent.update(physics=0.0, observations=0.0)
    steps, elapsed = step_randomly(game, seconds, seed)
    raw = raw_physics_rate(game.model, game.frame_skip, seconds, seed)
    peer = gym_rate(body, seconds, seed)
    game.close()
    rate = steps / elapsed
    rest = elapsed - spent["physics"] - spent["observations"]
    print(f"\n{game_id} ({body}), N={num_envs}, one core (nthread=1), {steps:,} env-steps:")
    print(
        f"  batched game        {rate:>10.0f} env-steps/s   ({rate / peer:.2f}x {_GYM_IDS[body]})"
    )
    print(
        f"  raw mj_step limit   {raw:>10.0f} env-steps/s   (one MjData, frame skip "
        f"{game.frame_skip}; the game reaches {rate / raw:.0%} of it)"
    )
    print(f"  gymnasium {_GYM_IDS[body]:<9} {peer:>10.0f} steps/s (one body per step)")
    for name, value in (*spent.items(), ("rules, resets, Python", rest)):
        print(f"  {name:<20}{value / steps * 1e6:>8.1f} us/env-step  ({value / elapsed:.0%})")


def _busy_core_seconds() -> float | None:
    """CPU seconds every process on the machine has used so far (Linux /proc/stat), or None."""
    try:
        with open("/proc/stat") as stat:
            fields = [int(x) for x in stat.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)
    return (sum(fields[:8]) - idle) / os.sysconf("SC_CLK_TCK")


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the table; returns 1 if the ant requirement is not met."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 16, 64], help="batch sizes")
    parser.add_argument("--bodies", nargs="+", default=["ant", "humanoid"])
    parser.add_argument("--games", nargs="+", default=["you_shall_not_pass", "sumo"])
    parser.add_argument("--seconds", type=float, default=1.0, help="timed seconds per timing")
    parser.add_argument(
        "--repeats", type=int, default=3, help="rounds per row, each beside its gym peer"
    )
    parser.add_argument("--nthread", type=int, default=None, help="game threads (default: CPUs)")
    parser.add_argument("--backend", default="auto", choices=["auto", "batch", "rollout", "loop"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--breakdown",
        action="store_true",
        help="one core: the ant game's time per part beside the raw physics limit, then exit",
    )
    args = parser.parse_args(argv)
    if args.breakdown:
        for game_id in args.games:
            breakdown(game_id, "ant", max(args.sizes), max(args.seconds, 3.0), args.seed)
        return 0

    # Another process may load the CPUs at any time, so each game row is timed in rounds right
    # beside its gymnasium peer (alternating which goes first), and the table shows the medians
    # over rounds of the two rates and of their per-round ratio.
    busy_start, own_start, wall_start = _busy_core_seconds(), time.process_time(), time.time()
    print(f"{'game':<20} {'body':<9} {'N':>4} {'env-steps/s':>12} {'gym peer':>12} {'ratio':>7}")
    ok = True
    for body in args.bodies:
        for game_id in args.games:
            for n in args.sizes:
                rates, peers = [], []
                for round_ in range(max(1, args.repeats)):
                    timed = []
                    for which in ("peer", "game") if round_ % 2 == 0 else ("game", "peer"):
                        if which == "peer":
                            timed.append(("peer", gym_rate(body, args.seconds, args.seed)))
                        else:
                            rate = game_rate(
                                game_id,
                                body,
                                n,
                                args.seconds,
                                args.seed,
                                args.nthread,
                                args.backend,
                            )
                            timed.append(("game", rate))
                    got = dict(timed)
                    rates.append(got["game"])
                    peers.append(got["peer"])
                ratio = float(np.median(np.array(rates) / np.array(peers)))
                rate, peer = float(np.median(rates)), float(np.median(peers))
                print(
                    f"{game_id:<20} {body:<9} {n:>4} {rate:>12.0f} {peer:>12.0f} {ratio:>7.2f}",
                    flush=True,
                )
                if body == "ant" and n == 64 and ratio < 1.0:
                    ok = False
    busy_end, wall = _busy_core_seconds(), time.time() - wall_start
    if busy_start is not None and busy_end is not None:
        # Rates are only comparable on an otherwise idle machine: say how busy it was.
        others = max(0.0, busy_end - busy_start - (time.process_time() - own_start))
        print(
            f"cpu: {os.cpu_count()} cores; other processes used {others:.0f} core-s "
            f"during this {wall:.0f} s run ({others / wall:.2f} cores on average)"
        )
    if "ant" in args.bodies and 64 in args.sizes:
        verdict = "met" if ok else "NOT met"
        print(f"requirement (ant games at N=64, median ratio >= 1 vs Ant-v5): {verdict}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
