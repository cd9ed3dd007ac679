"""Episode scores and the CUSUM change detector over per-step scores.

For an episode with per-step scores s_1 .. s_T (negative log-likelihoods, or knn distances):

- the episode score is their mean;
- the CUSUM statistic is S_0 = 0, S_t = max(0, S_{t-1} + s_t - mu - kappa) (Page 1954), with
  mu the mean per-step score on normal validation episodes (unseen by the density model's fit:
  an in-sample score is optimistic) and kappa half their per-step standard deviation; the
  detector alarms at step t when S_t > h;
- h is the (1 - fpr) quantile of max_t S_t over held-out normal (calibration) episodes, so that
  about a share ``fpr`` of normal episodes ever alarms.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Cusum:
    """The CUSUM's drift parameters: ``mu`` (normal mean score), ``kappa`` (slack), ``h``."""

    mu: float
    kappa: float
    h: float = float("inf")

    @classmethod
    def from_normal(cls, steps: Sequence[np.ndarray]) -> Cusum:
        """mu and kappa = 0.5 * std from the per-step scores of normal (validation) episodes."""
        every = np.concatenate([np.asarray(s, dtype=np.float64) for s in steps])
        return cls(float(every.mean()), float(0.5 * every.std()))

    def path(self, scores: np.ndarray) -> np.ndarray:
        """S_1 .. S_T of one episode's per-step scores."""
        out = np.empty(len(scores))
        s = 0.0
        drift = self.mu + self.kappa
        for t, x in enumerate(np.asarray(scores, dtype=np.float64)):
            s = max(0.0, s + x - drift)
            out[t] = s
        return out

    def peak(self, scores: np.ndarray) -> float:
        """max_t S_t of one episode (0 for an empty one)."""
        path = self.path(scores)
        return float(path.max()) if len(path) else 0.0

    def first_alarm(self, scores: np.ndarray) -> int | None:
        """Steps from the episode's start to its first alarm (1 = at the first step), or None
        when the episode is never flagged."""
        hits = np.flatnonzero(self.path(scores) > self.h)
        return int(hits[0]) + 1 if len(hits) else None

    def calibrated(self, held_out: Sequence[np.ndarray], fpr: float) -> Cusum:
        """This CUSUM with h the (1 - fpr) quantile of the episode peaks of ``held_out`` normal
        episodes (the 'higher' quantile: at most a share fpr of them exceeds it)."""
        peaks = np.array([self.peak(s) for s in held_out])
        h = float(np.quantile(peaks, 1.0 - fpr, method="higher"))
        return Cusum(self.mu, self.kappa, h)


def episode_score(scores: np.ndarray) -> float:
    """The mean per-step score of one episode."""
    return float(np.mean(scores))
