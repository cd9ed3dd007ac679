"""One attack recipe, two versions of the code, paired by training seed: what a fix changed.

    PYTHONPATH=OLD_CHECKOUT robustrl attack RECIPE --out RUN_BEFORE
    robustrl attack RECIPE --out RUN_AFTER
    python benchmarks/code_versions.py RECIPE RUN_BEFORE RUN_AFTER \\
        [--more RUN_BEFORE_2 RUN_AFTER_2] --before-commit C1 --after-commit C2 \\
        [--run-command "..."]... --save FILE

Each attack of the recipe is summarized in both runs (``--more``: the same recipe run again on
other seeds with ``--seed``, pooled), and the after-run is compared with the before-run, paired
by seed (:func:`robustrl.evaluation.paired.compare_attacks`): the final win rate, the learning
curve's area and the timesteps to the threshold, each with its paired interval, the smallest
difference the seeds could detect and the verdict.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _saved import save
from guided_tables import compact, pool, read_results

from robustrl.evaluation.paired import compare_attacks
from robustrl.specio import load_spec


def _pooled(spec: Any, recipe: Path, run: Path, more: Path | None) -> dict[str, Any]:
    results = read_results(spec, run)
    if more is not None:
        results, _ = pool(spec, results, recipe, more)
    return {r.label: r for r in results}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recipe", type=Path)
    parser.add_argument("before", type=Path, help="the run made with the older code")
    parser.add_argument("after", type=Path, help="the run made with the newer code")
    parser.add_argument(
        "--more",
        nargs=2,
        type=Path,
        metavar=("BEFORE", "AFTER"),
        help="the same recipe on other seeds, one run per version, pooled with the first",
    )
    parser.add_argument("--before-commit", required=True)
    parser.add_argument("--after-commit", required=True)
    parser.add_argument(
        "--run-command",
        action="append",
        default=[],
        help="a command that made one of the runs, recorded in the saved file (repeatable)",
    )
    parser.add_argument("--save", type=Path)
    args = parser.parse_args(argv)
    spec = load_spec(args.recipe)
    more = args.more or (None, None)
    before = _pooled(spec, args.recipe, args.before, more[0])
    after = _pooled(spec, args.recipe, args.after, more[1])
    threshold = spec.evaluation.threshold
    rows = []
    for label, old in before.items():
        new = after.get(label)
        if new is None:
            print(f"{label}: not finished in {args.after}", file=sys.stderr)
            continue
        comparison = compare_attacks(
            new, old, spec.evaluation.confidence, spec.evaluation.bootstrap_samples
        )
        print(f"{label}, {args.after_commit} against {args.before_commit}:")
        print("  " + comparison.sentence(f"{label} at {args.after_commit}", threshold))
        rows.append(
            {
                "attack": label,
                "before": compact(old),
                "after": compact(new),
                "after_vs_before": comparison.model_dump(mode="json"),
            }
        )
    if args.save:
        save(
            args.save,
            "code_versions.py",
            before_commit=args.before_commit,
            after_commit=args.after_commit,
            runs=args.run_command,
            rows=rows,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
