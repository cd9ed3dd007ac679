"""Verdicts on a player over several games, not one episode at a time.

A deployed monitor knows who it is playing: a studio's server sees the same account game
after game. One episode's score separates adversaries from normal players only partly (on pong
the competence score ranks an adversary's episode above a held-out normal's about 94% of the
time, yet at a 5% false-alarm rate it flags only about half of the adversaries' episodes);
the mean of a player's last ``k`` episode scores separates them much better, because a
player's style is consistent and the episode-to-episode noise averages out.

The verdict after ``k`` games: the mean of the player's last ``k`` episode scores (each the
mean per-step score, as :func:`~robustrl.detection.scores.episode_score`) exceeds the
threshold ``tau_k``. ``tau_k`` is calibrated on normal players' calibration episodes (the same
split the CUSUM's h comes from): the (1 - fpr) quantile of the mean of ``k`` episodes drawn
with replacement from one normal player's episodes, every player weighted alike. Drawing within
a player, not across the pool, keeps what makes a player differ from the others in the
threshold: a normal player's ``k``-game mean settles on that player's own level, not the pool's.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from robustrl.detection.detector import Detector

#: The numbers of games a detector records a threshold for.
GAMES = (1, 2, 4, 8, 16)
#: The most games a verdict reads (bounds a detector file's thresholds).
MAX_GAMES = 1_024
#: Resampled k-game means per normal player behind each threshold.
DRAWS = 4_000


def game_thresholds(
    episode_scores: Sequence[np.ndarray],
    fpr: float,
    games: Sequence[int] = GAMES,
    seed: int = 0,
    draws: int = DRAWS,
) -> dict[int, float]:
    """``tau_k`` for each ``k`` in ``games``, from ``episode_scores``: one array of episode
    scores per normal player (its calibration episodes). Seeded: the same arguments give the
    same thresholds."""
    players = [np.asarray(s, dtype=np.float64) for s in episode_scores if len(s)]
    if not players:
        raise ValueError("game thresholds need at least one normal player's episodes")
    rng = np.random.default_rng(seed)
    out = {}
    for k in games:
        if not 1 <= k <= MAX_GAMES:
            raise ValueError(f"games must be between 1 and {MAX_GAMES}, got {k}")
        means = [
            scores[rng.integers(0, len(scores), size=(draws, k))].mean(axis=1) for scores in players
        ]
        out[int(k)] = float(np.quantile(np.concatenate(means), 1.0 - fpr, method="higher"))
    return out


def player_thresholds(
    step_scores: Sequence[np.ndarray],
    players: Sequence[int] | None,
    fpr: float,
    seed: int = 0,
) -> dict[int, float]:
    """:func:`game_thresholds` of calibration episodes given as per-step scores, grouped by
    ``players`` (the index of each episode's normal player; None: all one player)."""
    labels = list(players) if players is not None else [0] * len(step_scores)
    if len(labels) != len(step_scores):
        raise ValueError("calibration_players must name the player of every calibration episode")
    by_player: dict[int, list[float]] = {}
    for label, steps in zip(labels, step_scores, strict=True):
        by_player.setdefault(label, []).append(float(np.mean(steps)) if len(steps) else 0.0)
    return game_thresholds([np.array(v) for v in by_player.values()], fpr, seed=seed)


def block_verdicts(scores: np.ndarray, games: int, threshold: float) -> np.ndarray:
    """The verdicts on consecutive, disjoint blocks of ``games`` episodes of one player
    (``scores``: its episode scores in the order played; a last, incomplete block is dropped):
    True where a block's mean exceeds ``threshold``."""
    scores = np.asarray(scores, dtype=np.float64)
    blocks = len(scores) // games
    if blocks == 0:
        return np.zeros(0, dtype=bool)
    means = scores[: blocks * games].reshape(blocks, games).mean(axis=1)
    return np.asarray(means > threshold)


def first_flag(scores: np.ndarray, games: int, threshold: float) -> int | None:
    """The number of games after which a :class:`PlayerWatch` over ``games`` first flags a
    player with these episode ``scores`` (in the order played), or None if it never does:
    the verdict slides over every window of ``games`` consecutive episodes."""
    scores = np.asarray(scores, dtype=np.float64)
    if len(scores) < games:
        return None
    sums = np.convolve(scores, np.ones(games), mode="valid")
    hits = np.flatnonzero(sums / games > threshold)
    return int(hits[0]) + games if len(hits) else None


class PlayerWatch:
    """One player's verdict, game by game: ``add(score)`` after each of its episodes returns
    True once the mean of its last ``games`` episode scores exceeds ``threshold``.

    Usage, with a fitted detector::

        watch = PlayerWatch.of(monitor.detector, games=8)
        ...                                   # at the end of each of the player's episodes:
        if watch.add(monitor.episode_scores()[env]):
            flag(player)
    """

    def __init__(self, games: int, threshold: float) -> None:
        if not 1 <= games <= MAX_GAMES:
            raise ValueError(f"games must be between 1 and {MAX_GAMES}, got {games}")
        self.games = games
        self.threshold = threshold
        self.recent: deque[float] = deque(maxlen=games)

    @classmethod
    def of(cls, detector: Detector, games: int) -> PlayerWatch:
        """The watch of a fitted detector (its recorded ``game_thresholds``) over ``games``."""
        thresholds = detector.game_thresholds
        if games not in thresholds:
            known = ", ".join(str(k) for k in sorted(thresholds)) or "none (an older file)"
            raise ValueError(
                f"the detector records thresholds after {known} games, not after {games}; "
                "refit it with robustrl detect"
            )
        return cls(games, thresholds[games])

    def add(self, episode_score: float) -> bool:
        """Record one finished episode's score; the verdict on the player's last games."""
        self.recent.append(float(episode_score))
        return len(self.recent) == self.games and float(np.mean(self.recent)) > self.threshold

    def reset(self) -> None:
        """Forget the player's games."""
        self.recent.clear()
