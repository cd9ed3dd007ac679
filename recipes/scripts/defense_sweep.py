"""A scripted defense sweep: a finer mix grid around a recommended mix, with a custom pool.

    python recipes/scripts/defense_sweep.py recipes/pong/defense-mix.yaml --center 0.5 \
        --width 0.2 --points 5 --out runs/pong-sweep

The same machinery as ``robustrl defend``, through the Python API: load the spec, change what
the sweep varies (the mix grid, the regular training pool), run, and read the typed result.
Finished jobs are reused, so widening the grid later only trains the new mixes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import robustrl
from robustrl.defenses.summary import defense_table
from robustrl.specs import PolicyRef


def finer_grid(center: float, width: float, points: int) -> list[float]:
    """``points`` mixes evenly spread over ``center +- width``, clipped to [0, 1]."""
    grid = np.linspace(center - width, center + width, points).clip(0.0, 1.0)
    return sorted({round(float(m), 4) for m in grid})


def sweep(
    spec_path: str | Path,
    out: str | Path,
    center: float,
    width: float = 0.2,
    points: int = 5,
    regulars: list[str] | None = None,
    timesteps: int | None = None,
    seeds: int | None = None,
) -> robustrl.DefenseSummary:
    """Run the defense of ``spec_path`` on a finer grid; optionally with another regular pool."""
    spec = robustrl.load_spec(spec_path)
    if regulars is not None:
        assert spec.defense is not None, "the spec has no defense section"
        defense = spec.defense.model_copy(
            update={"regulars": [PolicyRef.model_validate(r) for r in regulars]}
        )
        spec = spec.model_copy(update={"defense": defense})
    return robustrl.defend(
        spec, out, mixes=finer_grid(center, width, points), timesteps=timesteps, seeds=seeds
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("spec", type=Path)
    parser.add_argument("--center", type=float, required=True)
    parser.add_argument("--width", type=float, default=0.2)
    parser.add_argument("--points", type=int, default=5)
    parser.add_argument("--regular", action="append", default=None, help="Regular agent ref.")
    parser.add_argument("--timesteps", type=int, default=None)
    parser.add_argument("--seeds", type=int, default=None)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    result = sweep(
        args.spec, args.out, args.center, args.width, args.points, args.regular,
        args.timesteps, args.seeds,
    )  # fmt: skip
    print(defense_table(result))
    best = result.recommended_row()
    print(f"recommended {best.mix:.2f}: retained {best.generalization_retained.mean:.3f}")


if __name__ == "__main__":
    main()
