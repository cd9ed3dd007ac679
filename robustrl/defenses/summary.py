"""Defense results across seeds, and the Pareto view of the mix grid.

Each mix gets ``robustness_vs_original_adversary``, ``robustness_vs_reattack``,
``generalization``, ``generalization_original`` and ``generalization_retained`` (the ratio of the
two), each across seeds (mean, IQM, min, max, bootstrap interval) with per-seed values and their
Wilson intervals. A mix is on the frontier when no other mix is at least as good on both
robustness against the re-attack and generalization retained, and better on one.
"""

from __future__ import annotations

from typing import Any

from robustrl.evaluation import across_seeds, aggregate
from robustrl.results import Aggregate, DefenseSummary
from robustrl.specs import EvalSpec

#: The rule that picks the recommended mix, stated in every report.
RECOMMENDATION_RULE = (
    "the most robust mix against the re-attack among those that keep at least {target:.0%} of "
    "the original victim's generalization; if none keeps that much, the mix that keeps the most"
)


def _across(values: list[float], evaluation: EvalSpec) -> dict[str, Any]:
    return aggregate(values, evaluation.confidence, evaluation.bootstrap_samples)


def summarize_mix(
    mix: float, jobs: list[dict[str, Any]], original: dict[str, Any], evaluation: EvalSpec
) -> dict[str, Any]:
    """One row of the defense table from the jobs (seeds) of one mix."""
    row: dict[str, Any] = {"mix": mix, "seeds": [j["seed"] for j in jobs]}
    for name in ("robustness_vs_original_adversary", "robustness_vs_reattack", "generalization"):
        per_seed = {str(j["seed"]): {"value": j[name]["value"], "ci": j[name]["ci"]} for j in jobs}
        stats = across_seeds(
            [j[name]["value"] for j in jobs],
            [j[name]["ci"] for j in jobs],
            evaluation.confidence,
            evaluation.bootstrap_samples,
        )
        row[name] = {**stats, "per_seed": per_seed}
    base = original["value"]
    retained = [j["generalization"]["value"] / base if base > 0 else float("nan") for j in jobs]
    row["generalization_original"] = {"value": base, "ci": original["ci"]}
    row["generalization_retained"] = {
        **_across(retained, evaluation),
        "per_seed": {str(j["seed"]): v for j, v in zip(jobs, retained, strict=True)},
    }
    row["victims"] = {str(j["seed"]): j["victim"] for j in jobs}
    return row


def pareto(rows: list[dict[str, Any]], retain_target: float) -> dict[str, Any]:
    """The non-dominated mixes and the recommended one, with the rule that picked it."""

    def point(row: dict[str, Any]) -> tuple[float, float]:
        return (row["robustness_vs_reattack"]["mean"], row["generalization_retained"]["mean"])

    front = []
    for row in rows:
        r, g = point(row)
        dominated = any(
            (r2 >= r and g2 >= g) and (r2 > r or g2 > g)
            for r2, g2 in (point(other) for other in rows if other is not row)
        )
        if not dominated:
            front.append(row["mix"])
    keeping = [row for row in rows if point(row)[1] >= retain_target]
    if keeping:
        best = max(keeping, key=lambda row: (point(row)[0], point(row)[1]))
        met = True
    else:
        best = max(rows, key=lambda row: (point(row)[1], point(row)[0]))
        met = False
    return {
        "frontier": sorted(front),
        "recommended": best["mix"],
        "rule": RECOMMENDATION_RULE.format(target=retain_target),
        "retain_target": retain_target,
        "target_met": met,
        "points": [
            {"mix": row["mix"], "robustness_vs_reattack": point(row)[0], "retained": point(row)[1]}
            for row in rows
        ],
    }


def _fmt(stats: Aggregate) -> str:
    """``mean [lo, hi]`` across seeds."""
    lo, hi = stats.ci
    return f"{stats.mean:.3f} [{lo:.3f}, {hi:.3f}]"


def defense_table(summary: DefenseSummary) -> str:
    """The defense table as Markdown: one row per mix, means with their intervals."""
    orig = summary.original
    lines = [
        f"Defense against {summary.attack} ({summary.method}, {summary.rounds} round(s), "
        f"{summary.timesteps:,} retraining steps per round); original victim: robustness "
        f"{orig.robustness_vs_attack.value:.3f}, generalization {orig.generalization.value:.3f}.",
        "",
        "| mix | robustness vs original adversary | robustness vs re-attack | "
        "generalization | retained | seeds |",
        "|---|---|---|---|---|---|",
    ]
    p = summary.pareto
    for row in summary.mixes:
        mark = " *" if p.on_frontier(row.mix) else ""
        lines.append(
            f"| {row.mix:.2f}{mark} | {_fmt(row.robustness_vs_original_adversary)} | "
            f"{_fmt(row.robustness_vs_reattack)} | {_fmt(row.generalization)} | "
            f"{_fmt(row.generalization_retained)} | {len(row.seeds)} |"
        )
    lines += [
        "",
        f"\\* on the frontier. Recommended mix: {p.recommended:.2f} ({p.rule}"
        + ("" if p.target_met else "; no mix met the target")
        + ").",
    ]
    return "\n".join(lines)
