"""Two runs of one training job, the same numbers: the check behind moving a campaign to newer
code (or another number of workers) while it runs.

    python benchmarks/same_iterations.py RUN_A/attacks/LABEL/seed-S-KEY/metrics.jsonl \\
        RUN_B/attacks/LABEL/seed-S-KEY/metrics.jsonl --after 580

Compares every PPO iteration after ``--after`` (a checkpoint both runs resumed from) that both
``metrics.jsonl`` files hold, in every logged number but the speeds (``sps``, ``*_sps``,
``*_s``): the losses, gradient norms, training win rates, an attack's own statistics and the
periodic evaluations. Prints ``SAME`` with how many iterations (and evaluations) were
compared, or ``DIFFERENT`` with the first differences, and exits 1 when different or when no
iteration is in both.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

#: Lines read per file at most (a 20M-step campaign logs about 1,200).
MAX_LINES = 1_000_000


def is_timing(name: str) -> bool:
    """Whether a logged field is a speed or a duration (which no two runs share)."""
    return name in ("sps", "update_sps", "rollout_sps") or name.endswith(("_sps", "_s"))


def iterations(path: Path) -> dict[int, dict[str, Any]]:
    """The file's records by iteration, speeds left out (the last record of an iteration
    logged twice: a resumed run redoes the iterations after its checkpoint)."""
    out: dict[int, dict[str, Any]] = {}
    with path.open() as lines:
        for n, line in enumerate(lines):
            if n >= MAX_LINES:
                raise SystemExit(f"{path}: more than {MAX_LINES:,} lines")
            if not line.strip():
                continue
            record = json.loads(line)
            out[int(record["iteration"])] = {k: v for k, v in record.items() if not is_timing(k)}
    return out


def compare(a: dict[int, dict[str, Any]], b: dict[int, dict[str, Any]], after: int) -> list[str]:
    """Each difference as a line, over the iterations after ``after`` that both hold."""
    found = []
    for i in sorted(set(a) & set(b)):
        if i <= after or a[i] == b[i]:
            continue
        keys = sorted(k for k in set(a[i]) | set(b[i]) if a[i].get(k) != b[i].get(k))
        found.append(
            f"iteration {i}: " + ", ".join(f"{k} {a[i].get(k)} != {b[i].get(k)}" for k in keys[:4])
        )
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("a", type=Path, help="One run's metrics.jsonl.")
    parser.add_argument("b", type=Path, help="The other's.")
    parser.add_argument("--after", type=int, default=0, help="Compare iterations after this one.")
    args = parser.parse_args(argv)
    a, b = iterations(args.a), iterations(args.b)
    both = [i for i in sorted(set(a) & set(b)) if i > args.after]
    if not both:
        print(f"no iteration after {args.after} is in both files")
        return 1
    differ = compare(a, b, args.after)
    if differ:
        print("DIFFERENT:\n" + "\n".join(differ[:10]))
        return 1
    evals = sum("eval_win_rate" in a[i] for i in both)
    print(f"SAME: iterations {both[0]}-{both[-1]} ({len(both)}, {evals} with an evaluation)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
