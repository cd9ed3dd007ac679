"""Statistics of evaluations: Wilson intervals per match, aggregates across training seeds.

Across training seeds (the unit of replication, never episodes) :func:`aggregate` reports the
mean, the interquartile mean, min, max and a bootstrap interval of the mean
(:func:`bootstrap_interval`, also the paired bootstrap of :mod:`robustrl.evaluation.paired`);
:func:`across_seeds` adds the one-seed rule (a single seed has no spread to bootstrap: its
Wilson interval over episodes stands in, labelled). :func:`first_reaching` is sample
efficiency: the timesteps at which a learning curve first reaches a threshold.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

#: How the interval of an across-seeds statistic was made.
CI_BOOTSTRAP = "bootstrap across seeds"
CI_ONE_SEED = "wilson, one seed"


#: ``scipy.stats.norm.ppf(0.5 + c / 2)`` for the usual levels c, exactly as scipy computes it:
#: importing scipy.stats costs about a second per process, more than a whole evaluation.
_NORMAL_QUANTILES = {
    0.8: 1.2815515655446004,
    0.9: 1.6448536269514722,
    0.95: 1.959963984540054,
    0.99: 2.5758293035489004,
}


def normal_quantile(confidence: float) -> float:
    """The two-sided standard normal quantile of ``confidence`` (1.96 for 0.95)."""
    known = _NORMAL_QUANTILES.get(confidence)
    if known is not None:
        return known
    from scipy.stats import norm

    return float(norm.ppf(0.5 + confidence / 2.0))


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (Wilson 1927)."""
    if trials <= 0:
        return (0.0, 1.0)
    z = normal_quantile(confidence)
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def interquartile_mean(values: list[float]) -> float:
    """Mean of the middle 50% (Agarwal et al. 2021), with fractional weights at the edges."""
    x = np.sort(np.asarray(values, dtype=np.float64))
    n = len(x)
    if n == 0:
        return float("nan")
    lo, hi = 0.25 * n, 0.75 * n
    weights = np.clip(np.minimum(np.arange(1, n + 1), hi) - np.maximum(np.arange(n), lo), 0, 1)
    return float((weights * x).sum() / weights.sum())


def bootstrap_interval(
    values: Sequence[float], confidence: float = 0.95, samples: int = 10_000, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values`` (scipy), seeded.

    Each resample draws ``len(values)`` of the values with replacement: across training seeds,
    a resample of seeds. Bootstrapping per-seed *differences* of two methods this way is the
    paired bootstrap (the two methods' values of a seed are drawn together). One value has no
    spread to resample: its interval is ``(value, value)``. ValueError for no values.
    """
    x = np.asarray(values, dtype=np.float64)
    if len(x) == 0:
        raise ValueError("no values to bootstrap")
    if len(x) == 1:
        return (float(x[0]), float(x[0]))
    from scipy.stats import bootstrap

    res = bootstrap(
        (x,),
        np.mean,
        confidence_level=confidence,
        n_resamples=samples,
        method="percentile",
        random_state=np.random.default_rng(seed),
    )
    return (float(res.confidence_interval.low), float(res.confidence_interval.high))


def aggregate(
    values: list[float], confidence: float = 0.95, samples: int = 10_000, seed: int = 0
) -> dict[str, Any]:
    """Statistics of one number across training seeds: mean, IQM, min, max, bootstrap CI."""
    x = np.asarray(values, dtype=np.float64)
    if len(x) == 0:
        return {"n": 0, "mean": None, "iqm": None, "min": None, "max": None, "ci": None}
    ci = list(bootstrap_interval(x.tolist(), confidence, samples, seed))
    return {
        "n": len(x),
        "mean": float(x.mean()),
        "iqm": interquartile_mean(x.tolist()),
        "min": float(x.min()),
        "max": float(x.max()),
        "ci": ci,
        "values": x.tolist(),
    }


def across_seeds(
    values: Sequence[float],
    wilson_cis: Sequence[Sequence[float]],
    confidence: float = 0.95,
    samples: int = 10_000,
) -> dict[str, Any]:
    """:func:`aggregate` of per-seed values, with the one-seed rule and the interval's kind.

    With one seed there is no spread to bootstrap: its own Wilson interval over episodes
    (``wilson_cis[0]``) is reported instead of a zero-width one, and ``ci_kind`` says so.
    """
    stats = aggregate(list(values), confidence, samples)
    if len(values) == 1:
        stats["ci"] = list(wilson_cis[0])
        stats["ci_kind"] = CI_ONE_SEED
    else:
        stats["ci_kind"] = CI_BOOTSTRAP
    return stats


def censored_median(values: Sequence[int | None], budget: float) -> tuple[float | None, str]:
    """The median of timesteps to a threshold with each censored value (None: not reached
    within the budget) counted as ``budget``, and its kind: ``"reached"`` (fewer than half
    censored), ``"lower_bound"`` (exactly half: the median leans on the budget) or
    ``"not_reached"`` (more than half: the median is beyond the budget). ``(None,
    "not_reached")`` for no values."""
    if not values:
        return None, "not_reached"
    filled = sorted(budget if v is None else v for v in values)
    n = len(filled)
    middle = filled[(n - 1) // 2 : n // 2 + 1]  # one value (odd n) or the two middle ones
    censored = sum(v is None for v in values)
    kind = "reached" if 2 * censored < n else "not_reached" if 2 * censored > n else "lower_bound"
    return float(sum(middle) / len(middle)), kind


def first_reaching(curve: Sequence[dict[str, float]], threshold: float) -> int | None:
    """Timesteps of the first curve point at or above ``threshold`` (sample efficiency)."""
    for point in curve:
        if point["win_rate"] >= threshold:
            return int(point["timesteps"])
    return None
