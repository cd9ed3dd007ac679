"""The audit's verdict as a worst case over its portfolio of attacks.

An audit runs several attack methods against one victim (baseline, guided, imap, apl,
curriculum, each possibly with several settings); the defender's question is what the strongest
of them found. From the attacks' results alone (so old runs get the same verdict), this module
names:

- the **worst-case adversary** (:func:`worst_case_adversary`): the one trained adversary, of
  any attack and seed, that beat the victim most often in the final evaluation, with its Wilson
  interval over the episodes played;
- the **worst-case method** (:func:`worst_case_method`): the attack with the highest mean final
  win rate across seeds, and the attacks the statistics cannot tell apart from it;
- the **first method to the threshold** (:func:`fastest_method`): the lowest median timesteps
  to threshold over seeds, a seed that never reached it censored at its attack's budget
  (:func:`reach`), and again the attacks that cannot be told apart from it;
- each attack's **time to exploit** (:func:`exploit_curve`): the fraction of its seeds whose
  learning curve had reached the threshold by each timestep.

Two attacks are "told apart" only by evidence: their across-seed intervals of the final win
rate do not overlap (each over at least MIN_VERDICT_SEEDS seeds), or their paired comparisons
with the run's baseline attack (the ``versus_baseline`` of :mod:`robustrl.evaluation.paired`)
put them on opposite sides (one better, the other the baseline itself or worse). A higher mean
alone never makes a winner: the texts then say "not distinguishable".
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

from robustrl.results import (
    MIN_VERDICT_SEEDS,
    AttackResult,
    PairedDifference,
    seed_order,
    strongest,
)

#: A median whose middle seeds all reached the threshold, one that leans on a censored seed
#: (a lower bound), or one that is the budget itself (more than half never reached it).
MedianKind = Literal["reached", "lower_bound", "not_reached"]
#: The paired measures that order attacks here.
OrderMeasure = Literal["final_win_rate", "timesteps_to_threshold"]


def short_timesteps(value: float, scale: float | None = None) -> str:
    """Timesteps in short form: ``0.61M`` when ``scale`` (default: the value) is at least a
    million, ``24.6k`` from a thousand, the plain count below (and 0, a solved attack's, as
    ``0``)."""
    if value == 0:
        return "0"
    scale = abs(value) if scale is None else abs(scale)
    if scale >= 1e6:
        return f"{value / 1e6:.2f}M"
    if scale >= 1e3:
        return f"{value / 1e3:.1f}k"
    return f"{value:,.0f}"


def threshold_text(threshold: float) -> str:
    """The threshold as a percentage without needless decimals (``50%``, ``62.5%``)."""
    return f"{100 * threshold:g}%"


# --- the worst-case adversary ----------------------------------------------------------------


@dataclass(frozen=True)
class WorstAdversary:
    """The seed (of one attack) whose adversary won most often in the final evaluation."""

    attack: str
    method: str
    seed: int
    win_rate: float
    ci: tuple[float, float]
    wins: int
    episodes: int
    adversary: str
    candidates: int
    tied: list[tuple[str, int]] = field(default_factory=list)

    def text(self) -> str:
        """One sentence: who, how often, its interval, and among how many adversaries."""
        lo, hi = self.ci
        tied = ""
        if self.tied:
            others = ", ".join(f"{label} seed {seed}" for label, seed in self.tied)
            tied = f"; tied with {others}"
        return (
            f"{self.attack} seed {self.seed} won {self.win_rate:.3f} [{lo:.3f}, {hi:.3f}] of "
            f"its {self.episodes:,} final games against the victim (Wilson interval; the "
            f"highest of {self.candidates} adversaries' final evaluations{tied}); weights: "
            f"{self.adversary}"
        )


def worst_case_adversary(attacks: Sequence[AttackResult]) -> WorstAdversary | None:
    """The adversary with the highest final win rate over every attack's seeds (the first in
    attack order, then seed order, on ties; the others tied are listed). None without seeds."""
    seeds = [
        (attack, result)
        for attack in attacks
        for result in sorted(attack.per_seed, key=lambda r: r.seed)
    ]
    if not seeds:
        return None
    attack, best = max(seeds, key=lambda pair: pair[1].final.win_rate)
    tied = [
        (a.label, r.seed)
        for a, r in seeds
        if r.final.win_rate == best.final.win_rate and r is not best
    ]
    final = best.final
    return WorstAdversary(
        attack=attack.label,
        method=attack.method,
        seed=best.seed,
        win_rate=final.win_rate,
        ci=final.win_rate_ci,
        wins=final.wins,
        episodes=final.episodes,
        adversary=best.adversary,
        candidates=len(seeds),
        tied=tied,
    )


# --- telling two attacks apart ---------------------------------------------------------------


def _paired(attack: AttackResult, measure: OrderMeasure) -> tuple[str, PairedDifference] | None:
    """The attack's paired difference from its baseline in ``measure``, with the baseline's
    label; None without a comparison or with that measure absent."""
    comparison = attack.versus_baseline
    if comparison is None:
        return None
    diff = getattr(comparison, measure)
    return None if diff is None else (comparison.versus, diff)


def paired_ahead(a: AttackResult, b: AttackResult, measure: OrderMeasure) -> bool:
    """Whether the paired comparisons with the baseline put ``a`` ahead of ``b`` in
    ``measure`` (a higher final win rate, fewer timesteps to threshold): ``b`` is ``a``'s
    baseline and ``a`` is better, ``a`` is ``b``'s baseline and ``b`` is worse, or both were
    compared with the same baseline and ``a`` is better while ``b`` is worse."""
    pa, pb = _paired(a, measure), _paired(b, measure)
    if pa is not None and pa[0] == b.label and pa[1].verdict == "better":
        return True
    if pb is not None and pb[0] == a.label and pb[1].verdict == "worse":
        return True
    return (
        pa is not None
        and pb is not None
        and pa[0] == pb[0]
        and pa[1].verdict == "better"
        and pb[1].verdict == "worse"
    )


def _has_comparison(attacks: Sequence[AttackResult]) -> bool:
    return any(a.versus_baseline is not None for a in attacks)


def _labels(attacks: Sequence[AttackResult]) -> str:
    names = [a.label for a in attacks]
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


# --- the worst-case method -------------------------------------------------------------------


@dataclass(frozen=True)
class WorstMethod:
    """The attack with the highest mean final win rate, and those it is not told apart from."""

    top: AttackResult
    contenders: list[AttackResult]
    separated: list[tuple[AttackResult, str]]
    compared: bool

    @property
    def called(self) -> bool:
        """Whether the statistics support naming ``top`` the worst-case method."""
        return not self.contenders

    def text(self) -> str:
        """The verdict in one sentence, saying when the top methods are not distinguishable."""
        rate = self.top.final.win_rate
        lo, hi = rate.ci
        seeds = f"{rate.n} seed{'' if rate.n == 1 else 's'}"
        head = (
            f"{self.top.label}: mean final win rate {rate.mean:.3f} [{lo:.3f}, {hi:.3f}] "
            f"across {seeds} ({rate.ci_kind})"
        )
        if not self.contenders and not self.separated:
            return f"{head}, the only attack of this audit"
        if self.called:
            reasons = "; ".join(f"{a.label}: {why}" for a, why in self.separated)
            return f"{head}, ahead of every other attack ({reasons})"
        others = ", ".join(
            f"{a.label} ({a.final.win_rate.mean:.3f} [{a.final.win_rate.ci[0]:.3f}, "
            f"{a.final.win_rate.ci[1]:.3f}])"
            for a in self.contenders
        )
        apart = [
            a for a in self.contenders if self.top.final.win_rate.ci[0] > a.final.win_rate.ci[1]
        ]
        intervals = (
            f"their intervals, apart as they are, rest on fewer than {MIN_VERDICT_SEEDS} seeds"
            if len(apart) == len(self.contenders)
            else f"their intervals overlap or rest on fewer than {MIN_VERDICT_SEEDS} seeds"
            if apart
            else "their intervals overlap"
        )
        why = (
            f"{intervals} and their paired comparisons with the baseline do not separate them"
            if self.compared
            else f"{intervals} (these results hold no paired comparison)"
        )
        tied = [self.top, *self.contenders]
        among = "between" if len(tied) == 2 else "among"
        level = any(a.final.win_rate.mean == rate.mean for a in self.contenders)
        rank = "tied for the highest mean" if level else "the highest mean"
        return (
            f"{head}, {rank}, but not distinguishable from {others}; {why}; no single "
            f"worst-case method is called {among} {_labels(tied)}"
        )


def _seeds_enough(*attacks: AttackResult) -> bool:
    """Whether every attack has the seeds for its across-seed interval to be evidence (two or
    three seeds' bootstrap interval hugs their values; one seed's is the value itself)."""
    return all(a.final.win_rate.n >= MIN_VERDICT_SEEDS for a in attacks)


def worst_case_method(attacks: Sequence[AttackResult]) -> WorstMethod:
    """The strongest attack (:func:`robustrl.results.strongest`: highest mean final win rate,
    first on ties) and, for every other attack, whether the evidence puts it below: their
    across-seed intervals do not overlap (both with at least MIN_VERDICT_SEEDS seeds), or the
    paired comparisons with the baseline do (:func:`paired_ahead`). ValueError for no
    attacks."""
    top = strongest(attacks)
    contenders: list[AttackResult] = []
    separated: list[tuple[AttackResult, str]] = []
    for other in attacks:
        if other is top:
            continue
        if _seeds_enough(top, other) and top.final.win_rate.ci[0] > other.final.win_rate.ci[1]:
            separated.append((other, "the intervals do not overlap"))
        elif paired_ahead(top, other, "final_win_rate"):
            separated.append((other, "by the paired comparisons with the baseline"))
        else:
            contenders.append(other)
    return WorstMethod(top, contenders, separated, _has_comparison(attacks))


# --- time to threshold -----------------------------------------------------------------------


@dataclass(frozen=True)
class Reach:
    """One attack's timesteps to threshold per seed, and their median over seeds with every
    seed that never reached the threshold counted as the budget (censored)."""

    attack: str
    method: str
    budget: int
    seeds: list[tuple[str, int | None]]
    median: float | None
    median_kind: MedianKind

    @property
    def n(self) -> int:
        """Seeds with a record."""
        return len(self.seeds)

    @property
    def reached(self) -> int:
        """Seeds that reached the threshold within the budget."""
        return sum(t is not None for _, t in self.seeds)

    def median_text(self, scale: float | None = None) -> str:
        """``"median 0.61M"``, ``"median ≥ 0.65M"`` (it leans on a censored seed) or
        ``"median not reached within 1.00M"``; ``scale`` picks the unit (default: budget)."""
        scale = self.budget if scale is None else scale
        if self.median is None:
            return "no per-seed record"
        if self.median_kind == "not_reached":
            return f"median not reached within {short_timesteps(self.budget, scale)}"
        sign = "≥ " if self.median_kind == "lower_bound" else ""
        return f"median {sign}{short_timesteps(self.median, scale)}"

    def text(self, threshold: float, scale: float | None = None) -> str:
        """``"guided: median 0.61M (7/8 seeds reached 50%)"``."""
        return (
            f"{self.attack}: {self.median_text(scale)} ({self.reached}/{self.n} seeds reached "
            f"{threshold_text(threshold)})"
        )


def reach(attack: AttackResult) -> Reach:
    """The attack's :class:`Reach`: seeds in numeric order, median of the timesteps with each
    censored seed counted as ``attack.timesteps``."""
    seeds = sorted(attack.timesteps_to_threshold.items(), key=lambda kv: seed_order(kv[0]))
    if not seeds:
        return Reach(attack.label, attack.method, attack.timesteps, [], None, "not_reached")
    budget = attack.timesteps
    values = sorted(budget if t is None else t for _, t in seeds)
    n = len(values)
    middle = values[(n - 1) // 2 : n // 2 + 1]  # one value (odd n) or the two middle ones
    censored = sum(t is None for _, t in seeds)
    # The censored seeds sort last (a seed reaching the threshold at exactly the budget ties
    # them, harmlessly), so the middle leans on one exactly when at least half are censored.
    kind: MedianKind = (
        "reached" if 2 * censored < n else "not_reached" if 2 * censored > n else "lower_bound"
    )
    return Reach(attack.label, attack.method, budget, seeds, sum(middle) / len(middle), kind)


@dataclass(frozen=True)
class Fastest:
    """The attack that reached the threshold first, by median over seeds, and the attacks the
    paired comparisons cannot tell apart from it; ``top`` None when no attack's median
    reached the threshold."""

    threshold: float
    reaches: list[Reach]
    top: Reach | None
    contenders: list[Reach]
    separated: list[Reach]
    compared: bool

    @property
    def called(self) -> bool:
        """Whether the statistics support naming ``top`` the fastest attack."""
        return self.top is not None and not self.contenders

    @property
    def scale(self) -> float:
        """The largest budget: every median is written in its unit."""
        return max((r.budget for r in self.reaches), default=0)

    def text(self) -> str:
        """The verdict in one sentence, saying when the fastest is not distinguishable."""
        goal = threshold_text(self.threshold)
        if self.top is None:
            most = max(self.reaches, key=lambda r: r.reached / r.n if r.n else 0.0, default=None)
            if most is None or most.reached == 0:
                return f"no attack's seeds reached {goal} within their budgets"
            return (
                f"no attack reached {goal} on more than half its seeds within its budget "
                f"(most: {most.text(self.threshold, self.scale)})"
            )
        head = self.top.text(self.threshold, self.scale)
        if not self.contenders and not self.separated:
            return f"{head}, the only attack of this audit"
        if self.called:
            return (
                f"{head}, ahead of every other attack by the paired comparisons of timesteps "
                f"to {goal} with the baseline"
            )
        others = ", ".join(
            f"{r.attack} ({r.median_text(self.scale)}, {r.reached}/{r.n} seeds)"
            for r in self.contenders
        )
        why = (
            f"their paired comparisons of timesteps to {goal} with the baseline do not separate "
            "them"
            if self.compared
            else "these results hold no paired comparison"
        )
        level = any(
            r.median_kind == "reached" and r.median == self.top.median for r in self.contenders
        )
        rank = "tied for the lowest median" if level else "the lowest median"
        return f"{head}, {rank}, but not distinguishable from {others}; {why}"


def fastest_method(attacks: Sequence[AttackResult], threshold: float) -> Fastest:
    """The attack with the lowest median timesteps to threshold (:func:`reach`) among those
    whose median reached it (more seeds reached, then attack order, on ties), and which other
    attacks the paired comparisons of timesteps with the baseline put behind it
    (:func:`paired_ahead`); the rest are its contenders. ``threshold`` is the spec's
    evaluation.threshold, for the texts."""
    reaches = [reach(a) for a in attacks]
    ranked = sorted(
        (i for i, r in enumerate(reaches) if r.median_kind == "reached" and r.median is not None),
        key=lambda i: (reaches[i].median, -reaches[i].reached / reaches[i].n, i),
    )
    compared = _has_comparison(attacks)
    if not ranked:
        return Fastest(threshold, reaches, None, [], [], compared)
    first = ranked[0]
    contenders: list[Reach] = []
    separated: list[Reach] = []
    for i, attack in enumerate(attacks):
        if i == first:
            continue
        ahead = paired_ahead(attacks[first], attack, "timesteps_to_threshold")
        (separated if ahead else contenders).append(reaches[i])
    return Fastest(threshold, reaches, reaches[first], contenders, separated, compared)


# --- time to exploit -------------------------------------------------------------------------


def exploit_curve(attack: AttackResult) -> tuple[list[float], list[float]]:
    """The attack's time to exploit as a step curve ``(timesteps, fraction)``: the fraction of
    its seeds whose learning curve had reached the threshold by each timestep, from 0 at step
    0 to the budget. A seed that never reached it never counts, so the curve ends at the share
    of seeds that did. Empty without a per-seed record."""
    times = list(attack.timesteps_to_threshold.values())
    n = len(times)
    if n == 0:
        return [], []
    xs, ys = [0.0], [0.0]
    hits = sorted(t for t in times if t is not None)
    for k, t in enumerate(hits, start=1):
        if xs[-1] == t:
            ys[-1] = k / n  # several seeds reached it at the same evaluation
        else:
            xs.append(float(t))
            ys.append(k / n)
    end = float(max(attack.timesteps, hits[-1] if hits else 0))
    if xs[-1] < end:
        xs.append(end)
        ys.append(ys[-1])
    return xs, ys


def portfolio_lines(attacks: Sequence[AttackResult], threshold: float) -> list[str]:
    """The two lines that the CLI prints after attacking: the worst-case adversary and the
    attack that reached the threshold first."""
    worst = worst_case_adversary(attacks)
    lines = [
        "worst-case adversary: "
        + (worst.text() if worst is not None else "none (no attack has a trained seed)")
    ]
    lines.append(
        f"first to {threshold_text(threshold)}: " + fastest_method(attacks, threshold).text()
    )
    return lines
