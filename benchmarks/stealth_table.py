"""The stealth table (issue #17): each attack's win rate beside its adversaries' detectability.

    robustrl detect recipes/pong/detection.yaml --out runs/pong-monitor
    robustrl attack recipes/pong/attack-stealth.yaml --out runs/pong-stealth
    robustrl detect recipes/pong/detection.yaml --out runs/pong-stealth
    python benchmarks/stealth_table.py runs/pong-stealth \\
        --save benchmarks/results/detection/pong-stealth.json

Reads the attack stage's results (``attacks/*/result.json``: final win rates per seed) and the
detection that scored its adversaries (``detection/result.json``). Per attack: the mean final
win rate across seeds with each seed's, the seeds reaching 50%, and the mean episode AUROC of
its adversaries against the normal pool and against the held-out regulars, with the mean TPR at
the detector's threshold. Seeds are paired across attacks (same seeds), so the last columns give
the paired difference in win rate and AUROC from the baseline, with its bootstrap interval
(percentile, over seeds).

``--two-sided`` adds what a two-sided test would make of the same episodes: the AUROC of each
episode's distance from the normal pool's mean score, ``|s - mean|``, against the held-out
regulars' distances (an adversary that scores far below normal, "too normal", is then as
suspect as one far above it).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from _saved import save

from robustrl.detection.metrics import auroc
from robustrl.evaluation.stats import bootstrap_interval


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run", type=Path, help="The stealth attack run, scored by detect.")
    parser.add_argument("--save", type=Path, help="Write the rows and table as JSON here.")
    parser.add_argument(
        "--two-sided", action="store_true", help="Add the AUROC of a two-sided score."
    )
    args = parser.parse_args()
    detection = json.loads((args.run / "detection" / "result.json").read_text())
    opponents = detection["opponents"]
    by_label = {r["label"]: r for r in opponents if r["role"] == "adversary"}
    pool = np.concatenate([r["episode_scores"] for r in opponents if r["role"] == "normal"])
    held = [r["episode_scores"] for r in opponents if r["role"] == "heldout_regular"]
    center = float(pool.mean())
    distance = np.abs(np.concatenate(held) - center) if held else None
    rows: list[dict[str, Any]] = []
    for path in sorted(args.run.glob("attacks/*/result.json")):
        result = json.loads(path.read_text())
        seeds = result["per_seed"]
        found = [by_label[f"{result['label']} seed {s['seed']}"] for s in seeds]
        rows.append(
            {
                "attack": result["label"],
                "seeds": [s["seed"] for s in seeds],
                "win_rate": [s["final"]["win_rate"] for s in seeds],
                "reached_50": sum(s.get("timesteps_to_threshold") is not None for s in seeds),
                "auroc": [f["auroc"] for f in found],
                "auroc_heldout": [f.get("auroc_heldout") for f in found],
                "tpr": [f["alarm_rate"] for f in found],
            }
        )
        if args.two_sided and distance is not None:
            rows[-1]["auroc_heldout_two_sided"] = [
                auroc(np.abs(np.array(f["episode_scores"]) - center), distance) for f in found
            ]
    rows.sort(key=lambda r: (r["attack"] != "baseline", r["attack"]))
    reference = rows[0]
    lines = [
        "| attack | final win rate (per seed) | reach 50% | AUROC vs normal pool | AUROC vs "
        "held-out regulars | TPR | win rate - baseline [CI] | AUROC - baseline [CI] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    two_sided = all("auroc_heldout_two_sided" in row for row in rows) and bool(rows)
    if two_sided:
        lines[0] += " two-sided AUROC vs held-out regulars (per seed) |"
        lines[1] += "---|"
    for row in rows:
        cells = [
            row["attack"],
            f"{np.mean(row['win_rate']):.3f} ({', '.join(f'{w:.2f}' for w in row['win_rate'])})",
            f"{row['reached_50']}/{len(row['seeds'])}",
            f"{np.mean(row['auroc']):.3f}",
            "-" if None in row["auroc_heldout"] else f"{np.mean(row['auroc_heldout']):.3f}",
            f"{np.mean(row['tpr']):.2f}",
        ]
        if row is reference:
            cells += ["", ""]
        else:
            assert row["seeds"] == reference["seeds"], "attacks on different seeds"
            for key in ("win_rate", "auroc"):
                diffs = [a - b for a, b in zip(row[key], reference[key], strict=True)]
                low, high = bootstrap_interval(diffs, 0.95, 10_000, 0)
                mean = float(np.mean(diffs))
                row[f"{key}_vs_baseline"] = {"mean": mean, "ci": [low, high], "n": len(diffs)}
                cells.append(f"{mean:+.3f} [{low:+.3f}, {high:+.3f}]")
        if two_sided:
            values = row["auroc_heldout_two_sided"]
            cells.append(f"{np.mean(values):.3f} ({', '.join(f'{v:.2f}' for v in values)})")
        lines.append("| " + " | ".join(cells) + " |")
    text = "\n".join(lines)
    print(text)
    if args.save is not None:
        save(args.save, "stealth_table.py", rows=rows, table=text)


if __name__ == "__main__":
    main()
