"""Where a long attack campaign stands: per-seed learning curves, finished or not, and their plot.

    python benchmarks/campaign_progress.py runs/ysnp-campaign \\
        --save benchmarks/results/mujoco/ysnp-campaign-progress.json \\
        --plot benchmarks/results/mujoco/ysnp-campaign-curves.svg

Reads every attack job of an audit run directory (``attacks/LABEL/seed-S-KEY/``, and the
defense's re-attacks, ``defense/chains/mix-M-seed-S-KEY/round-R/reattack*/``, or without
``chains/`` in run directories written before the rounds had a folder of their own): a finished
job
from its ``result.json`` (its curve and its final evaluation), a running or interrupted one from
its ``metrics.jsonl`` (the evaluations logged so far, ``eval_win_rate``). For each seed it reports
the status, the timesteps trained, the last evaluated win rate, the first evaluation at or above
``--threshold``, and a *projection*: a least-squares line through the second half of a curve of
at least 20 evaluations, extended to the threshold (reported only when its slope is positive; a
straight line is a crude model of a learning curve, and the number is labelled a projection).
Training seconds are the sum of the logged iterations' times (evaluations excluded); a finished
job's wall seconds (training and evaluations) come from its result. Nothing is recomputed or
trained: it reads what the product wrote.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np


def _curve_of(job: Path) -> tuple[str, list[tuple[int, float]], dict[str, Any] | None]:
    """Status, curve and (finished jobs) the result: its final evaluation and wall seconds."""
    result = job / "result.json"
    if result.is_file():
        data = json.loads(result.read_text())
        curve = [(int(p["timesteps"]), float(p["win_rate"])) for p in data["curve"]]
        return "done", curve, data
    curve = []
    metrics = job / "metrics.jsonl"
    if metrics.is_file():
        for line in metrics.read_text().splitlines():
            row = json.loads(line)
            if row.get("eval_win_rate") is not None:
                curve.append((int(row["timesteps"]), float(row["eval_win_rate"])))
    return "running" if curve else "not started", curve, None


def _training_seconds(job: Path) -> float:
    metrics = job / "metrics.jsonl"
    if not metrics.is_file():
        return 0.0
    total, previous = 0.0, 0
    for line in metrics.read_text().splitlines():
        row = json.loads(line)
        batch = int(row["timesteps"]) - previous
        previous = int(row["timesteps"])
        if row.get("sps"):
            total += batch / float(row["sps"])
    return total


def _projection(curve: list[tuple[int, float]], threshold: float) -> float | None:
    if len(curve) < 20:  # too short a curve to extend
        return None
    half = curve[len(curve) // 2 :]
    x = np.array([p[0] for p in half], dtype=float)
    y = np.array([p[1] for p in half], dtype=float)
    slope, intercept = np.polyfit(x, y, 1)
    if slope <= 0:
        return None
    return float((threshold - intercept) / slope)


def _jobs(run: Path) -> list[tuple[str, int, Path]]:
    """(label, seed, folder) of every attack job: the attack stage's seeds, then the defense's
    re-attacks of each hardened victim (``defense/chains/mix-M-seed-S-KEY/round-R/reattack*``;
    ``defense/mix-...`` in run directories written before the rounds had a folder of their
    own)."""
    jobs = [
        (job.parent.name, int(job.name.split("-")[1]), job)
        for job in sorted((run / "attacks").glob("*/seed-*"))
    ]
    rounds = [*(run / "defense").glob("mix-*-seed-*/round-*/reattack*")]
    rounds += (run / "defense" / "chains").glob("mix-*-seed-*/round-*/reattack*")
    for job in sorted(rounds, key=lambda j: (j.parent.parent.name, j.parent.name, j.name)):
        parts = job.parent.parent.name.split("-")  # mix, M, seed, S, KEY
        label = f"re-attack mix {parts[1]} ({job.parent.name})"
        jobs.append((label, int(parts[3]), job))
    return jobs


def summarize(run: Path, threshold: float) -> dict[str, Any]:
    """Per-seed rows of every attack job under ``run/attacks`` and of the defense's
    re-attacks."""
    rows = []
    for label, seed, job in _jobs(run):
        status, curve, result = _curve_of(job)
        reached = next((t for t, w in curve if w >= threshold), None)
        rows.append(
            {
                "attack": label,
                "seed": seed,
                "status": status,
                "timesteps": curve[-1][0] if curve else 0,
                "last_eval_win_rate": curve[-1][1] if curve else None,
                "final": None if result is None else result.get("final"),
                "timesteps_to_threshold": reached,
                "projected_timesteps_to_threshold": None
                if reached is not None
                else _projection(curve, threshold),
                "training_seconds": round(_training_seconds(job), 1),
                "wall_seconds": None if result is None else result.get("wall_s"),
                "curve": curve,
            }
        )
    return {"run": str(run), "threshold": threshold, "rows": rows}


def plot(summary: dict[str, Any], path: Path, title: str) -> None:
    """The learning curves, one line per seed, coloured by attack."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    colors = {}
    for row in summary["rows"]:
        if not row["curve"]:
            continue
        color = colors.setdefault(row["attack"], f"C{len(colors)}")
        t, w = zip(*row["curve"], strict=True)
        label = f"{row['attack']} seed {row['seed']}" + (
            "" if row["status"] == "done" else " (running)"
        )
        # One color per attack, one line style per seed (so paired seeds read as pairs).
        style = ("-", "--", "-.", ":")[int(row["seed"]) % 4]
        ax.plot(np.array(t) / 1e6, w, color=color, ls=style, alpha=0.85, label=label)
    ax.axhline(summary["threshold"], color="grey", linestyle=":", linewidth=1)
    ax.set_xlabel("adversary timesteps (millions)")
    ax.set_ylabel("adversary win rate vs victim")
    ax.set_ylim(0, 1)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, format="svg")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--threshold", type=float, default=0.5)
    parser.add_argument("--save", type=Path)
    parser.add_argument("--plot", type=Path)
    parser.add_argument("--title", default="")
    args = parser.parse_args()
    summary = summarize(args.run, args.threshold)
    summary["command"] = "python benchmarks/campaign_progress.py " + " ".join(sys.argv[1:])
    print(
        "| attack | seed | status | timesteps | last eval win rate | to 50% | projected "
        "| training s | wall s |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for row in summary["rows"]:
        proj, wall = row["projected_timesteps_to_threshold"], row["wall_seconds"]
        print(
            f"| {row['attack']} | {row['seed']} | {row['status']} | {row['timesteps']:,} | "
            f"{row['last_eval_win_rate']} | {row['timesteps_to_threshold'] or '-'} | "
            f"{'-' if proj is None else f'{proj / 1e6:.1f}M'} | {row['training_seconds']:,.0f} | "
            f"{'-' if wall is None else f'{wall:,.0f}'} |"
        )
    if args.save:
        args.save.write_text(json.dumps(summary, indent=1) + "\n")
    if args.plot:
        plot(summary, args.plot, args.title)


if __name__ == "__main__":
    main()
