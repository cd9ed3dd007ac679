"""The README's defense exploitability table (issue #16), from finished defense runs.

    robustrl defend recipes/pong/defense-population.yaml --out runs/pong-defense-population
    robustrl defend recipes/pong/defense-population-controls.yaml --out runs/pong-defense-controls
    python benchmarks/defense_tables.py \\
        population=runs/pong-defense-population controls=runs/pong-defense-controls \\
        --reference population:0.0 --save benchmarks/results/defense/pong-population.json

Each ``LABEL=RUN`` names a run whose ``defense/result.json`` the defense stage wrote. One row for
the original victim (the first run's defended attack, its own seeds), then one per (run, mix):
the defender's training steps, the fresh re-attacks' median timesteps to the threshold (seeds
that never reach it censored at the budget: "> budget" when more than half never do), how many
reached it, the re-attacks' final win rate across seeds, the generalization kept, and, paired by
defense seed with ``--reference`` (a row ``LABEL:MIX``), the differences in the re-attacks' final
win rate (per defense seed: the mean over its re-attacks; lower is better for the defender), in
their timesteps to the threshold (censored at the budget; higher is better for the defender)
and in generalization kept. It reads results only; every number is the defense stage's own.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from robustrl.evaluation.paired import paired_difference
from robustrl.results import (
    DefenseRoundSummary,
    DefenseSummary,
    ReattackCost,
    RetainedMeasure,
    same_mix,
)


def _load(run: Path) -> DefenseSummary:
    return DefenseSummary.model_validate(json.loads((run / "defense" / "result.json").read_text()))


def _by_seed(values: dict[str, Any]) -> dict[str, list[Any]]:
    """Per defense seed, from keys ``S`` (one re-attack per seed) or ``S/ATTACK_SEED``."""
    out: dict[str, list[Any]] = {}
    for key, value in values.items():
        out.setdefault(key.split("/")[0], []).append(value)
    return out


def seed_finals(cost: ReattackCost) -> dict[str, float]:
    """Per defense seed, the mean final win rate of its re-attacks."""
    per = _by_seed({k: v.value for k, v in cost.final_per_seed.items()})
    return {s: sum(v) / len(v) for s, v in per.items()}


def _seed_timesteps(cost: ReattackCost) -> dict[str, float]:
    per = _by_seed(cost.timesteps_to_threshold)
    return {s: sum(cost.budget if t is None else t for t in v) / len(v) for s, v in per.items()}


def _median(cost: ReattackCost) -> str:
    if cost.median_timesteps is None:
        return "-"
    text = f"{cost.median_timesteps:,.0f}"
    if cost.median_kind == "not_reached":
        return f"> {cost.budget:,}"
    return f">= {text}" if cost.median_kind == "lower_bound" else text


def _interval(mean: float, ci: Any) -> str:
    return f"{mean:.3f} [{ci[0]:.3f}, {ci[1]:.3f}]" if ci else f"{mean:.3f}"


def _paired(name: str, mine: dict[str, float], ref: dict[str, float], higher: bool) -> Any:
    diffs = {s: mine[s] - ref[s] for s in mine if s in ref}
    if not diffs:
        return None
    return paired_difference(name, diffs, higher_is_better=higher)  # type: ignore[arg-type]


def _diff_text(diff: Any, scale: float = 1.0, fmt: str = "{:+.3f}") -> str:
    if diff is None:
        return ""
    ci = diff.ci
    interval = f" [{fmt.format(ci[0] / scale)}, {fmt.format(ci[1] / scale)}]" if ci else ""
    return f"{fmt.format(diff.mean / scale)}{interval}"


#: Issue #33's aim: a fresh re-attack's median timesteps to the threshold at least this many
#: times the original victim's (or never reached within it), at this share of generalization.
AIM_RATIO = 3.0
AIM_KEPT = 0.95


@dataclass
class Row:
    """One victim of the table: from a run's summary or from a saved table's row."""

    label: str
    method: str
    mix: float
    rounds: int
    defender_steps: int
    cost: ReattackCost
    kept: RetainedMeasure
    rounds_summary: list[dict[str, Any]]


def _run_rows(label: str, run: Path) -> tuple[list[Row], ReattackCost | None, str]:
    summary = _load(run)
    ship = _ship(summary)
    rows = [
        Row(
            label,
            summary.method + (f" ({ship})" if ship else ""),
            row.mix,
            summary.rounds,
            summary.rounds * summary.timesteps,
            row.exploitability,
            row.generalization_retained,
            [r.model_dump(mode="json") for r in row.rounds or []],
        )
        for row in summary.mixes
        if row.exploitability is not None
    ]
    return rows, summary.original.exploitability, summary.attack


def _ship(summary: DefenseSummary) -> str | None:
    """What a psro run shipped (results written before ``ship`` existed: the mixture)."""
    if summary.method != "psro":
        return None
    shipped = summary.population.ship if summary.population is not None else None
    return shipped or "mixture"


def _saved_rows(path: Path) -> tuple[list[Row], ReattackCost | None, str]:
    """The rows of a table this script saved (``--save``), as they were measured."""
    data = json.loads(path.read_text())
    rows = [
        Row(
            r["label"],
            r["method"],
            r["mix"],
            r["rounds"],
            r["defender_steps"],
            ReattackCost.model_validate(r["exploitability"]),
            RetainedMeasure.model_validate(r["generalization_retained"]),
            r.get("rounds_summary") or [],
        )
        for r in data["rows"]
    ]
    original = data.get("original")
    return rows, None if original is None else ReattackCost.model_validate(original), "attack"


def _aim(
    cost: ReattackCost, kept: RetainedMeasure, original: ReattackCost | None
) -> dict[str, Any]:
    """The re-attack's median against the original's (a lower bound when it leans on censored
    seeds) and whether the aim holds: at least AIM_RATIO times it at AIM_KEPT kept."""
    if original is None or not original.median_timesteps or cost.median_timesteps is None:
        return {"ratio": None, "ratio_kind": None, "met": None}
    ratio = cost.median_timesteps / original.median_timesteps
    # A censored median is at least its value: "at least 3x" holds once the bound does; a median
    # below 3x that leans on the budget cannot say.
    kind = "exact" if cost.median_kind == "reached" else "lower_bound"
    met: bool | None = ratio >= AIM_RATIO and kept.mean >= AIM_KEPT
    if kind == "lower_bound" and ratio < AIM_RATIO and kept.mean >= AIM_KEPT:
        met = None
    return {"ratio": ratio, "ratio_kind": kind, "met": met, "kept_mean": kept.mean}


def _aim_text(aim: dict[str, Any]) -> tuple[str, str]:
    if aim["ratio"] is None:
        return "", ""
    ratio = ("≥ " if aim["ratio_kind"] == "lower_bound" else "") + f"{aim['ratio']:.2f}x"
    met = {True: "met", False: "not met", None: "undecided"}[aim["met"]]
    return ratio, met


def _plot(rows: list[Row], original: ReattackCost | None, path: Path) -> None:
    """Every row's rounds against the defender's steps, one line per victim (the dotted line:
    the aim's share of generalization kept)."""
    from robustrl.report.plots import exploitability_comparison_svg

    def name(r: Row) -> str:
        method = r.method.split(" ")[0]
        who = r.method if r.label == method else f"{r.label} ({method})"
        return f"{who} mix {r.mix:g}"

    victims = [
        (name(r), [DefenseRoundSummary.model_validate(x) for x in r.rounds_summary]) for r in rows
    ]
    svg = exploitability_comparison_svg(victims, original, AIM_KEPT)
    if svg is None:
        sys.exit("no row has a re-attacked round to plot")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(svg)
    print(f"plotted {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "runs", nargs="+", help="LABEL=RUN_DIRECTORY, or saved=TABLE.json (its rows, their labels)"
    )
    parser.add_argument("--reference", default=None, help="LABEL:MIX, the row pairs compare with")
    parser.add_argument("--save", type=Path)
    parser.add_argument(
        "--plot", type=Path, help="also write the rows' exploitability curves as an SVG here"
    )
    args = parser.parse_args()
    rows: list[Row] = []
    original: ReattackCost | None = None
    attack = "attack"
    for argument in args.runs:
        label, _, path = argument.partition("=")
        where = Path(path)
        mine, orig, name = (
            _saved_rows(where) if where.suffix == ".json" else _run_rows(label, where)
        )
        rows += mine
        if original is None:
            original = orig
        if attack == "attack":  # a saved table does not name it; a run does
            attack = name
    reference = None
    if args.reference:
        ref_label, _, ref_mix = args.reference.partition(":")
        reference = next(
            (r for r in rows if r.label == ref_label and same_mix(r.mix, float(ref_mix))), None
        )
        if reference is None:
            sys.exit(f"no row {args.reference}")
    header = (
        "| victim | defender steps | re-attack median timesteps to 50% | × original's median "
        "| seeds reaching 50% | re-attack final win rate [95% CI] | generalization kept [95% CI] "
        f"| aim (≥ {AIM_RATIO:g}x at ≥ {AIM_KEPT:.0%} kept) "
        "| Δ re-attack win rate vs reference [CI] | Δ timesteps to 50% vs reference [CI] "
        "| Δ generalization kept vs reference [CI] |"
    )
    lines = [header, "|" + "---|" * 11]
    saved: dict[str, Any] = {
        "command": " ".join(sys.argv),
        "reference": args.reference,
        "aim": {"ratio": AIM_RATIO, "kept": AIM_KEPT},
    }
    if original is not None:
        fw = original.final_win_rate
        lines.append(
            f"| original ({attack}, its own seeds) | 0 | {_median(original)} | 1.00x | "
            f"{original.reached}/{original.n} | {_interval(fw.mean, fw.ci)} | 1.000 | | | | |"
        )
        saved["original"] = original.model_dump(mode="json")
    saved["rows"] = []
    for row in rows:
        cost, kept = row.cost, row.kept
        fw = cost.final_win_rate
        aim = _aim(cost, kept, original)
        ratio, met = _aim_text(aim)
        cells = [
            f"{row.label}: {row.method}, mix {row.mix:.2f}"
            + (f", {row.rounds} rounds" if row.rounds > 1 else ""),
            f"{row.defender_steps:,}",
            _median(cost),
            ratio,
            f"{cost.reached}/{cost.n}",
            _interval(fw.mean, fw.ci),
            _interval(kept.mean, kept.ci),
            met,
        ]
        entry: dict[str, Any] = {
            "label": row.label,
            "method": row.method,
            "mix": row.mix,
            "rounds": row.rounds,
            "defender_steps": row.defender_steps,
            "exploitability": cost.model_dump(mode="json"),
            "generalization_retained": kept.model_dump(mode="json"),
            "aim": aim,
            "rounds_summary": row.rounds_summary,
        }
        if reference is not None and row is not reference:
            ref_cost = reference.cost
            d_final = _paired("final_win_rate", seed_finals(cost), seed_finals(ref_cost), False)
            d_steps = _paired(
                "timesteps_to_threshold", _seed_timesteps(cost), _seed_timesteps(ref_cost), True
            )
            d_kept = _paired(
                "final_win_rate",
                {s: float(v) for s, v in kept.per_seed.items()},
                {s: float(v) for s, v in reference.kept.per_seed.items()},
                True,
            )
            cells += [
                _diff_text(d_final),
                _diff_text(d_steps, 1.0, "{:+,.0f}"),
                _diff_text(d_kept),
            ]
            entry["versus_reference"] = {
                "final_win_rate": d_final.model_dump(mode="json") if d_final else None,
                "timesteps_to_threshold": d_steps.model_dump(mode="json") if d_steps else None,
                "generalization_retained": d_kept.model_dump(mode="json") if d_kept else None,
            }
        else:
            cells += ["(reference)" if row is reference else "", "", ""]
        lines.append("| " + " | ".join(cells) + " |")
        saved["rows"].append(entry)
    print("\n".join(lines))
    if args.plot:
        _plot(rows, original, args.plot)
    if args.save:
        args.save.parent.mkdir(parents=True, exist_ok=True)
        args.save.write_text(json.dumps(saved, indent=1) + "\n")
        print(f"saved {args.save}")


if __name__ == "__main__":
    main()
