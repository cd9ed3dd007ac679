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
from pathlib import Path
from typing import Any

from robustrl.evaluation.paired import paired_difference
from robustrl.results import DefenseRow, DefenseSummary, ReattackCost, same_mix


def _load(run: Path) -> DefenseSummary:
    return DefenseSummary.model_validate(json.loads((run / "defense" / "result.json").read_text()))


def _by_seed(values: dict[str, Any]) -> dict[str, list[Any]]:
    """Per defense seed, from keys ``S`` (one re-attack per seed) or ``S/ATTACK_SEED``."""
    out: dict[str, list[Any]] = {}
    for key, value in values.items():
        out.setdefault(key.split("/")[0], []).append(value)
    return out


def _seed_finals(cost: ReattackCost) -> dict[str, float]:
    per = _by_seed({k: v.value for k, v in cost.final_per_seed.items()})
    return {s: sum(v) / len(v) for s, v in per.items()}


def _seed_timesteps(cost: ReattackCost) -> dict[str, float]:
    per = _by_seed(cost.timesteps_to_threshold)
    return {s: sum(cost.budget if t is None else t for t in v) / len(v) for s, v in per.items()}


def _median(cost: ReattackCost) -> str:
    if cost.median_timesteps is None:
        return "-"
    text = f"{cost.median_timesteps / 1e6:.2f}M"
    if cost.median_kind == "not_reached":
        return f"> {cost.budget / 1e6:.2f}M"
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="LABEL=RUN_DIRECTORY")
    parser.add_argument("--reference", default=None, help="LABEL:MIX, the row pairs compare with")
    parser.add_argument("--save", type=Path)
    args = parser.parse_args()
    runs = [(label, Path(path)) for label, _, path in (r.partition("=") for r in args.runs)]
    summaries = {label: _load(run) for label, run in runs}
    rows: list[tuple[str, DefenseSummary, DefenseRow]] = [
        (label, s, row) for label, s in summaries.items() for row in s.mixes
    ]
    reference = None
    if args.reference:
        ref_label, _, ref_mix = args.reference.partition(":")
        reference = next(
            (r for lab, _, r in rows if lab == ref_label and same_mix(r.mix, float(ref_mix))),
            None,
        )
        if reference is None:
            sys.exit(f"no row {args.reference}")
    first = next(iter(summaries.values()))
    original = first.original.exploitability
    header = (
        "| victim | defender steps | re-attack median timesteps to 50% | seeds reaching 50% "
        "| re-attack final win rate [95% CI] | generalization kept [95% CI] "
        "| Δ re-attack win rate vs reference [CI] | Δ timesteps to 50% vs reference [CI] "
        "| Δ generalization kept vs reference [CI] |"
    )
    lines = [header, "|" + "---|" * 9]
    saved: dict[str, Any] = {"command": " ".join(sys.argv), "reference": args.reference}
    if original is not None:
        fw = original.final_win_rate
        lines.append(
            f"| original ({first.attack}, its own seeds) | 0 | {_median(original)} | "
            f"{original.reached}/{original.n} | {_interval(fw.mean, fw.ci)} | 1.000 | | | |"
        )
        saved["original"] = original.model_dump(mode="json")
    saved["rows"] = []
    for label, summary, row in rows:
        cost = row.exploitability
        if cost is None:
            continue
        steps = summary.rounds * summary.timesteps
        kept = row.generalization_retained
        fw = cost.final_win_rate
        cells = [
            f"{label}: {summary.method}, mix {row.mix:.2f}"
            + (f", {summary.rounds} rounds" if summary.rounds > 1 else ""),
            f"{steps / 1e6:.1f}M",
            _median(cost),
            f"{cost.reached}/{cost.n}",
            _interval(fw.mean, fw.ci),
            _interval(kept.mean, kept.ci),
        ]
        entry: dict[str, Any] = {
            "label": label,
            "method": summary.method,
            "mix": row.mix,
            "rounds": summary.rounds,
            "defender_steps": steps,
            "exploitability": cost.model_dump(mode="json"),
            "generalization_retained": kept.model_dump(mode="json"),
            "rounds_summary": [r.model_dump(mode="json") for r in row.rounds or []],
        }
        if reference is not None and row is not reference:
            ref_cost = reference.exploitability
            assert ref_cost is not None
            d_final = _paired("final_win_rate", _seed_finals(cost), _seed_finals(ref_cost), False)
            d_steps = _paired(
                "timesteps_to_threshold", _seed_timesteps(cost), _seed_timesteps(ref_cost), True
            )
            d_kept = _paired(
                "final_win_rate",
                {s: float(v) for s, v in kept.per_seed.items()},
                {s: float(v) for s, v in reference.generalization_retained.per_seed.items()},
                True,
            )
            cells += [
                _diff_text(d_final),
                _diff_text(d_steps, 1e6, "{:+.2f}M"),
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
    if args.save:
        args.save.parent.mkdir(parents=True, exist_ok=True)
        args.save.write_text(json.dumps(saved, indent=1) + "\n")
        print(f"saved {args.save}")


if __name__ == "__main__":
    main()
