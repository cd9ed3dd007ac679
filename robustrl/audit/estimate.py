"""What an audit will cost, shown by ``robustrl validate`` before anything trains.

The budget is the training timesteps of every job: each attack's ``timesteps x seeds`` (none
for a solved attack, ``exact``), and per
defense mix and seed ``rounds x (defense.timesteps + the re-attack's timesteps)`` (population:
``rounds x (defense.timesteps + population_seeds x attack.timesteps)``). The wall time is that
budget over a throughput measured here, on this machine: the victim's game stepped for about a
second at the first attack's ``num_envs`` with the victim acting, scaled by
:data:`TRAINING_OVERHEAD` for PPO's updates, and spread over the jobs that run at once (the
executor's workers, at most the CPU cores). It is a rough projection (the guided attack and the
evaluations cost more), stated as such.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np

from robustrl.games.base import Game
from robustrl.policies.actor import Actor, forget
from robustrl.specs import POPULATION_METHODS, AuditSpec

#: Training steps/s = rollout steps/s / this (PPO's update epochs, the learning-curve and final
#: evaluations, a guided attack's gradients). Calibrated on the connect-four quick audit on 2
#: shared cores: 491,520 timesteps measured at 571 s of wall time, where the rollout alone
#: stepped at about 1,300 steps/s per job (docs/guide/bring-your-own-agent.md).
TRAINING_OVERHEAD = 3.0


@dataclass(frozen=True)
class Budget:
    """The audit's training timesteps per stage and a projected wall time for each."""

    attacks: int
    defense: int
    steps_per_s: float
    parallel: int
    defense_parallel: int = 1

    @property
    def total(self) -> int:
        """Timesteps of every job together."""
        return self.attacks + self.defense

    @property
    def attacks_wall_s(self) -> float:
        """Projected wall time of the attack stage in seconds."""
        return self.attacks / max(self.steps_per_s, 1e-9) / self.parallel

    @property
    def defense_wall_s(self) -> float:
        """Projected wall time of the defense stage (its re-attacks included) in seconds."""
        return self.defense / max(self.steps_per_s, 1e-9) / self.defense_parallel

    @property
    def wall_s(self) -> float:
        """Projected wall time in seconds (the stages run one after the other)."""
        return self.attacks_wall_s + self.defense_wall_s

    def describe(self) -> str:
        """One line: the budget in timesteps (plies in a turn-based game) and the projected
        time, per stage."""
        defense = (
            f"defense {self.defense:,} (about {_duration(self.defense_wall_s)})"
            if self.defense
            else "no defense"
        )
        return (
            f"budget {self.total:,} timesteps: attacks {self.attacks:,} (about "
            f"{_duration(self.attacks_wall_s)}), {defense}; about {_duration(self.wall_s)} in "
            f"all on this machine ({self.steps_per_s:,.0f} training steps/s per job, measured, "
            f"{self.parallel} attack jobs at once)"
        )


def _duration(seconds: float) -> str:
    """``seconds`` as minutes or hours, rounded for a projection."""
    minutes = seconds / 60
    if minutes < 1:
        return "under 1 min"
    return f"{minutes:,.0f} min" if minutes < 120 else f"{minutes / 60:,.1f} h"


def timesteps(spec: AuditSpec) -> tuple[int, int]:
    """(attack timesteps, defense timesteps incl. re-attacks) of ``spec``."""
    attacks = sum(a.training_timesteps * a.seeds for a in spec.attacks)
    defense = spec.defense
    if defense is None or not spec.attacks:
        return attacks, 0
    chosen = next((a for a in spec.attacks if a.label == defense.attack), spec.attacks[0])
    per = (
        defense.rounds * (defense.timesteps + defense.population_seeds * chosen.training_timesteps)
        if defense.method in POPULATION_METHODS
        else defense.rounds * (defense.timesteps + chosen.training_timesteps)
    )
    return attacks, per * len(defense.mixes) * defense.seeds


#: Measured rollout rates of this process, by game, victim, seat, batch and duration.
_RATES: dict[tuple[str, str, int, int, float], float] = {}


def rollout_rate(game: Game, seat: int, victim: Actor, seconds: float = 1.0) -> float:
    """Steps per second of ``game`` (all its environments) with ``victim`` at ``seat`` acting
    and uniformly random (legal where masked) moves at the other seat."""
    from robustrl.games.scripted import scripted_player

    other = scripted_player("random", game, 1 - seat, seed=0)
    obs = game.reset(0)
    forget(victim)
    steps = 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds or steps == 0:
        mine = victim.act(obs[seat], deterministic=False)
        theirs = other.act(obs[1 - seat])
        obs = game.step(*((mine, theirs) if seat == 0 else (theirs, mine))).obs
        steps += game.num_envs
    return steps / (time.perf_counter() - start)


def estimate(spec: AuditSpec, seat: int, victim: Actor, seconds: float = 1.0) -> Budget:
    """The budget of ``spec`` and its projected wall time on this machine."""
    from robustrl.games import make

    attacks, defense = timesteps(spec)
    envs = spec.attacks[0].ppo.num_envs if spec.attacks else 16
    # Measured once per game, victim, seat and batch in a process: validating many specs of
    # one game (robustrl validate recipes/*.yaml) times its rollouts once.
    key = (spec.victim.game.model_dump_json(), spec.victim.policy.ref, seat, envs, seconds)
    if key not in _RATES:
        with make(spec.victim.game, num_envs=envs) as game:
            _RATES[key] = rollout_rate(game, seat, victim, seconds)
    rate = _RATES[key] / TRAINING_OVERHEAD
    cores = os.cpu_count() or 1
    workers = spec.executor.workers or cores
    limit = max(1, min(workers, cores))
    jobs = sum(a.seeds for a in spec.attacks) or 1
    defense_jobs = len(spec.defense.mixes) * spec.defense.seeds if spec.defense else 1
    return Budget(
        attacks,
        defense,
        rate,
        int(np.clip(jobs, 1, limit)),
        int(np.clip(defense_jobs, 1, limit)),
    )
