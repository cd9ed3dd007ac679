"""Tic-tac-toe: the exact best response's win against each round's victim, per defense.

Reads result files of ``benchmarks/defense_exact_ttt.py --attack exact`` (each defense's
per-seed ``round_best_responses``: every round's exact best response to what the round shipped)
and draws one panel per set of defense seeds: per defense, each seed's curve (thin) and their
mean (thick), from the original victim at round 0, on a log scale. A defense in several files
of one set (the control and PFSP are in the distilled and the mixture files, the 10-round files
extend them) is drawn once, from the file with the most rounds.

    python benchmarks/plot_exact_rounds.py \\
        benchmarks/results/exact/ttt-exact-oracle-10.json \\
        benchmarks/results/exact/ttt-exact-oracle.json \\
        benchmarks/results/exact/ttt-exact-oracle-mixture.json \\
        benchmarks/results/exact/ttt-exact-oracle-10-confirm.json \\
        benchmarks/results/exact/ttt-exact-oracle-confirm.json \\
        benchmarks/results/exact/ttt-exact-oracle-mixture-confirm.json \\
        --save benchmarks/results/exact/ttt-exact-oracle-rounds.svg
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

#: A defense's label in the plot, by its key and what PSRO shipped.
LABELS = {
    "control": "control (mix 0.0, regulars only)",
    "population": "PFSP, mix 0.5",
    "psro/distilled": "PSRO, distilled network",
    "psro/mixture": "PSRO, Nash mixture",
}


def curves(results: list[dict[str, Any]]) -> dict[tuple[int, ...], dict[str, dict[str, Any]]]:
    """Per set of seeds, per defense label: ``{"seeds": {seed: [(round, exact win), ...]},
    "steps": plies a round}``; the longest when several files hold a defense."""
    panels: dict[tuple[int, ...], dict[str, dict[str, Any]]] = {}
    for result in results:
        settings = result.get("settings", {})
        if settings.get("attack") != "exact":
            raise SystemExit("expected result files of --attack exact (round_best_responses)")
        panel = panels.setdefault(tuple(result["seeds"]), {})
        original = result["original"]["exact_win"]
        for d in result["defenses"]:
            key = d["key"] if d["key"] != "psro" else f"psro/{settings.get('ship', 'mixture')}"
            per_seed = {}
            for seed, entry in d["per_seed"].items():
                rounds = entry.get("round_best_responses")
                if not rounds:
                    raise SystemExit(f"{key} seed {seed}: no round_best_responses (re-measure)")
                per_seed[seed] = [(0, original)] + [(r["round"], r["exact_win"]) for r in rounds]
            longest = max(len(v) for v in per_seed.values())
            known = panel.get(key)
            if known is None or longest > max(len(v) for v in known["seeds"].values()):
                panel[key] = {"seeds": per_seed, "steps": int(settings.get("steps", 0))}
    return panels


def plot(panels: dict[tuple[int, ...], dict[str, dict[str, Any]]]) -> str:
    """The panels as an SVG file's text."""
    import numpy as np
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    from robustrl.report.plots import HEIGHT, WIDTH, attack_color, figure_svg, plot_style

    with plot_style():
        fig = Figure(figsize=(WIDTH * 1.6, HEIGHT * 1.15))
        axes = fig.subplots(1, len(panels), sharey=True, squeeze=False)[0]
        for ax, (seeds, defenses) in zip(axes, panels.items(), strict=True):
            steps = 0
            for i, key in enumerate(k for k in LABELS if k in defenses):
                color = attack_color(i)
                series = defenses[key]["seeds"]
                steps = defenses[key]["steps"] or steps
                for points in series.values():
                    xs, ys = zip(*points, strict=True)
                    ax.plot(xs, ys, color=color, lw=0.7, alpha=0.35)
                n = min(len(v) for v in series.values())
                xs = [r for r, _ in next(iter(series.values()))[:n]]
                mean = np.mean([[w for _, w in v[:n]] for v in series.values()], axis=0)
                ax.plot(xs, mean, color=color, lw=2.0, marker="o", ms=3.5, label=LABELS[key])
            ax.set_yscale("log")
            ax.set_title(f"defense seeds {seeds[0]}-{seeds[-1]}")
            ax.set_xlabel(f"round (0: the original victim; {steps:,} plies a round)")
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        axes[0].set_ylabel("exact best response's win probability")
        axes[0].legend(loc="lower left")
        return figure_svg(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", nargs="+", type=Path, help="Result files (--attack exact).")
    parser.add_argument("--save", type=Path, required=True, help="The SVG to write.")
    args = parser.parse_args(argv)
    panels = curves([json.loads(p.read_text()) for p in args.results])
    args.save.write_text(plot(panels))
    print(f"plotted {args.save}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
