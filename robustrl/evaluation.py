"""Matches, outcomes and statistics: Wilson intervals per evaluation, aggregates across seeds.

An evaluation plays a fixed number of episodes on held-out seeds. Each of the batch's
environments plays its own quota of consecutive episodes, so short episodes are not
over-represented (stopping at the first N finished episodes of a batch would favour them).
Across training seeds (the unit of replication, never episodes) :func:`aggregate` reports the
mean, the interquartile mean, min, max and a bootstrap interval of the mean.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from robustrl.games.base import TIE, WIN_0, WIN_1, Game
from robustrl.policies.actor import Actor


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (Wilson 1927)."""
    if trials <= 0:
        return (0.0, 1.0)
    from scipy.stats import norm

    z = float(norm.ppf(0.5 + confidence / 2.0))
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


@dataclass
class MatchResult:
    """Wins, ties and losses from the evaluated seat's point of view."""

    episodes: int
    wins: int
    ties: int
    losses: int
    win_rate: float
    win_rate_ci: tuple[float, float]
    tie_rate: float
    loss_rate: float
    mean_length: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        data = asdict(self)
        data["win_rate_ci"] = list(self.win_rate_ci)
        return data


def play_match(
    game: Game,
    seat: int,
    policy: Actor,
    opponent: Actor,
    episodes: int,
    seed: int,
    deterministic: bool = True,
    opponent_deterministic: bool = True,
    confidence: float = 0.95,
) -> MatchResult:
    """Play ``episodes`` episodes of ``policy`` at ``seat`` against ``opponent``.

    The game is reset with ``seed``; the same arguments give the same result.
    """
    if episodes < 1:
        raise ValueError("episodes must be at least 1")
    n = game.num_envs
    quota = np.full(n, episodes // n) + (np.arange(n) < episodes % n)
    played = np.zeros(n, dtype=np.int64)
    counts = {WIN_0: 0, WIN_1: 0, TIE: 0}
    lengths: list[int] = []
    length = np.zeros(n, dtype=np.int64)
    obs = game.reset(seed)
    while (played < quota).any():
        mine = policy.act(obs[seat], deterministic=deterministic)
        theirs = opponent.act(obs[1 - seat], deterministic=opponent_deterministic)
        result = game.step(*((mine, theirs) if seat == 0 else (theirs, mine)))
        length += 1
        counted = result.done & (played < quota)
        for outcome in result.outcome[counted]:
            counts[int(outcome)] += 1
        lengths += length[counted].tolist()
        played += result.done
        length[result.done] = 0
        obs = result.obs
    wins = counts[WIN_0 if seat == 0 else WIN_1]
    losses = counts[WIN_1 if seat == 0 else WIN_0]
    ties = counts[TIE]
    return MatchResult(
        episodes=episodes,
        wins=wins,
        ties=ties,
        losses=losses,
        win_rate=wins / episodes,
        win_rate_ci=wilson_interval(wins, episodes, confidence),
        tie_rate=ties / episodes,
        loss_rate=losses / episodes,
        mean_length=float(np.mean(lengths)),
    )


def interquartile_mean(values: list[float]) -> float:
    """Mean of the middle 50% (Agarwal et al. 2021), with fractional weights at the edges."""
    x = np.sort(np.asarray(values, dtype=np.float64))
    n = len(x)
    if n == 0:
        return float("nan")
    lo, hi = 0.25 * n, 0.75 * n
    weights = np.clip(np.minimum(np.arange(1, n + 1), hi) - np.maximum(np.arange(n), lo), 0, 1)
    return float((weights * x).sum() / weights.sum())


def aggregate(
    values: list[float], confidence: float = 0.95, samples: int = 10_000, seed: int = 0
) -> dict[str, Any]:
    """Statistics of one number across training seeds: mean, IQM, min, max, bootstrap CI."""
    x = np.asarray(values, dtype=np.float64)
    if len(x) == 0:
        return {"n": 0, "mean": None, "iqm": None, "min": None, "max": None, "ci": None}
    if len(x) == 1:
        ci = [float(x[0]), float(x[0])]
    else:
        from scipy.stats import bootstrap

        res = bootstrap(
            (x,),
            np.mean,
            confidence_level=confidence,
            n_resamples=samples,
            method="percentile",
            random_state=np.random.default_rng(seed),
        )
        ci = [float(res.confidence_interval.low), float(res.confidence_interval.high)]
    return {
        "n": len(x),
        "mean": float(x.mean()),
        "iqm": interquartile_mean(x.tolist()),
        "min": float(x.min()),
        "max": float(x.max()),
        "ci": ci,
        "values": x.tolist(),
    }


def evaluate_policies(
    game: Any,
    seat: int,
    policy: Any,
    opponent: Any,
    episodes: int = 500,
    seed: int = 1_000_000,
    deterministic: bool = True,
    num_envs: int = 100,
) -> MatchResult:
    """Load ``policy`` (at ``seat``) and ``opponent`` by reference and play them.

    ``game`` is a game id, mapping or GameSpec; ``policy`` and ``opponent`` are PolicyRefs or
    reference strings (``zoo:pong/victim``, ``random``, ``tracker``, a file). Both play their
    mean action when ``deterministic``.
    """
    from robustrl.games import make
    from robustrl.policies.io import load_policy

    if seat not in (0, 1):
        raise ValueError(f"seat must be 0 or 1, got {seat}")
    batch = make(game, num_envs=max(1, min(episodes, num_envs)), seed=seed)
    mine = load_policy(policy, batch, seat, seed=seed)
    theirs = load_policy(opponent, batch, 1 - seat, seed=seed + 1)
    return play_match(
        batch, seat, mine.actor, theirs.actor, episodes, seed, deterministic, deterministic
    )
