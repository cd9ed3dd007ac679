"""Retraining a policy from its own weights against a weighted pool of fixed opponents.

This is the engine of the defense (the victim against a mix of adversaries and regular agents)
and of zoo fine-tuning. A policy without a critic gets a fresh value head, which is first
trained with the actor frozen (``warmup_steps``): otherwise the first PPO updates would follow
advantages computed from an untrained value function and undo what the victim knows.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from robustrl.games import make
from robustrl.policies.recurrent import Trainable
from robustrl.rl.opponents import OpponentPool, PoolMember
from robustrl.rl.ppo import Extension, PPOTrainer, TrainResult
from robustrl.rl.progress import TrainingProgress
from robustrl.specs import GameSpec, PPOConfig

WARMUP_DIR = "warmup"
TRAIN_DIR = "train"


@dataclass
class RetrainResult:
    """What a retraining run did: its steps, time and whether its value head was fresh."""

    timesteps: int
    warmup_timesteps: int
    wall_s: float
    steps_per_s: float
    fresh_critic: bool
    last_metrics: dict[str, Any]


def pool_members(
    entries: Sequence[tuple[str, Any, float]], deterministic: bool = True
) -> list[PoolMember]:
    """Pool members from ``(name, actor, weight)``; entries of weight 0 are dropped."""
    members = [
        PoolMember(name, actor, float(weight), deterministic=deterministic)
        for name, actor, weight in entries
        if weight > 0
    ]
    if not members:
        raise ValueError("the retraining pool has no opponent with a positive weight")
    return members


def retrain_policy(
    policy: Trainable,
    game: GameSpec,
    seat: int,
    opponents: Sequence[PoolMember],
    ppo: PPOConfig,
    timesteps: int,
    seed: int,
    out: str | Path,
    warmup_steps: int = 0,
    resume: bool = True,
    progress: bool = True,
    label: str = "retrain",
    extensions: Sequence[Extension] = (),
    always_warm_up: bool = False,
) -> tuple[Trainable, RetrainResult]:
    """Train ``policy`` at ``seat`` against ``opponents`` (drawn per episode by weight).

    Returns the trained policy (a new object when a critic had to be added) and a summary.
    Checkpoints land in ``out/warmup`` and ``out/train``; with ``resume`` a killed run goes on
    from them. ``warmup_steps`` train only the value head first, for a fresh critic (or for
    any critic with ``always_warm_up``).
    """
    out = Path(out)
    fresh = policy.critic is None
    if fresh:
        policy = policy.with_fresh_critic(seed)
    batch = make(game, num_envs=ppo.num_envs, seed=seed)
    pool = OpponentPool(list(opponents), ppo.num_envs, seed)
    warmed, warmed_up = 0, None
    if warmup_steps > 0 and (fresh or always_warm_up):
        warmup = PPOTrainer(
            batch,
            seat,
            policy,
            pool,
            ppo,
            warmup_steps,
            seed + 101,
            out / WARMUP_DIR,
            resume=resume,
            frozen_actor=True,
        )
        with TrainingProgress(f"{label} value warm-up", warmup.total_timesteps, progress) as bar:
            warmed_up = warmup.train(bar)
        warmed = warmed_up.timesteps
    trainer = PPOTrainer(
        batch, seat, policy, pool, ppo, timesteps, seed, out / TRAIN_DIR, extensions, resume=resume
    )
    with TrainingProgress(label, trainer.total_timesteps, progress) as bar:
        trained: TrainResult = trainer.train(bar)
    # each trainer's time over every process that ran it (a resumed job adds its checkpoint's)
    wall = trained.wall_s + (0.0 if warmed_up is None else warmed_up.wall_s)
    batch.close()
    return policy, RetrainResult(
        timesteps=trained.timesteps,
        warmup_timesteps=warmed,
        wall_s=round(wall, 2),
        steps_per_s=round(trained.steps_per_s, 1),
        fresh_critic=fresh,
        last_metrics={k: v for k, v in trained.last_metrics.items() if isinstance(v, (int, float))},
    )
