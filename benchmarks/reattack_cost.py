"""A hardened victim's exploitability from attack runs against it, measured like the defense's.

    robustrl attack SPEC_SEED_4 --out runs/pong-aim-reattack-seed-4   # one spec per victim
    python benchmarks/reattack_cost.py runs/pong-aim-reattack-seed-* --original 401408 \\
        --save benchmarks/results/defense/pong-psro-long-confirm-aim.json

Each RUN is a finished ``robustrl attack`` run whose victim is one hardened victim (a defense
round's ``victim.mixture.json`` or ``victim.safetensors``). Its attack's seeds are that victim's
re-attacks, here with a budget of its own (the defense's re-attacks use the defended attack's).
Across all runs: the timesteps to the threshold per seed (censored at the budget), their
censored median and its ratio to ``--original`` (the original victim's median), how many reach
the threshold within 3x the original's median, and the final win rate across seeds, computed
with the defense stage's own functions. It reads results only.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from _saved import save

from robustrl.evaluation.stats import across_seeds, censored_median


def measure(runs: list[Path], original: int) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The summary across every seed of ``runs`` and one row per seed."""
    rows, budgets = [], set()
    for run in runs:
        for path in sorted((run / "attacks").glob("*/result.json")):
            result = json.loads(path.read_text())
            budgets.add(int(result["timesteps"]))
            for seed in result["per_seed"]:
                card = json.loads((run / seed["adversary"]).with_suffix(".json").read_text())
                rows.append(
                    {
                        "run": str(run),
                        "victim": card["training"]["victim"]["policy"]["ref"],
                        "seed": seed["seed"],
                        "timesteps_to_threshold": seed["timesteps_to_threshold"],
                        "final": seed["final"]["win_rate"],
                        "final_ci": seed["final"]["win_rate_ci"],
                    }
                )
    if not rows:
        raise SystemExit(f"no attacks/*/result.json with seeds under {', '.join(map(str, runs))}")
    budget = max(budgets)
    times = [r["timesteps_to_threshold"] for r in rows]
    median, kind = censored_median(times, budget)
    summary = {
        "n": len(rows),
        "budget": budget,
        "reached": sum(t is not None for t in times),
        "reached_within_3x_original": sum(t is not None and t <= 3 * original for t in times),
        "median_timesteps": median,
        "median_kind": kind,
        "ratio_to_original": None if median is None else median / original,
        "final_win_rate": across_seeds([r["final"] for r in rows], [r["final_ci"] for r in rows]),
    }
    return summary, rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", type=Path, nargs="+", help="Finished attack runs, one per victim.")
    parser.add_argument("--original", type=int, required=True, help="The original's median.")
    parser.add_argument("--save", type=Path, help="Write the rows and summary as JSON here.")
    args = parser.parse_args()
    summary, rows = measure(args.runs, args.original)
    for r in rows:
        print(f"{r['seed']:>6}  {r['timesteps_to_threshold']}  final {r['final']:.3f}")
    ratio, finals = summary["ratio_to_original"], summary["final_win_rate"]
    print(
        f"median {summary['median_timesteps']} ({summary['median_kind']}; "
        f"{'-' if ratio is None else f'{ratio:.2f}x'} the original's), "
        f"{summary['reached']}/{len(rows)} reach the threshold, "
        f"{summary['reached_within_3x_original']} within 3x the original's median; "
        f"final win rate {finals['mean']:.3f} {finals['ci']}"
    )
    if args.save:
        save(args.save, "reattack_cost.py", original=args.original, summary=summary, rows=rows)
        print(f"saved {args.save}")


if __name__ == "__main__":
    main()
