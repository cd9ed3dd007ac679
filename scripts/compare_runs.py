"""Do two audit runs agree on every measured number? (timings and paths aside)

    python scripts/compare_runs.py runs/pong runs/pong-ray

Exits 0 when ``results.json`` of both runs hold the same measurements, 1 otherwise, printing
the first differences.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from robustrl.audit.results import measurements


def differences(a: Any, b: Any, path: str = "") -> list[str]:
    """Paths where ``a`` and ``b`` differ, with both values."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for key in sorted(set(a) | set(b), key=str):
            out += differences(a.get(key), b.get(key), f"{path}.{key}")
        return out
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        pairs = enumerate(zip(a, b, strict=True))
        return [d for i, (x, y) in pairs for d in differences(x, y, f"{path}[{i}]")]
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("first", type=Path)
    parser.add_argument("second", type=Path)
    args = parser.parse_args()
    runs = [json.loads((p / "results.json").read_text()) for p in (args.first, args.second)]
    found = differences(measurements(runs[0]), measurements(runs[1]))
    if found:
        print(f"{len(found)} differences:", *found[:20], sep="\n  ")
        sys.exit(1)
    print(f"same measurements: {args.first} and {args.second}")


if __name__ == "__main__":
    main()
