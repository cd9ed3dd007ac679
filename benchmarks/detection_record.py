"""An audit run's detection stage as a small result file, with its share of the wall time.

    robustrl audit recipes/pong/detection.yaml --out runs/pong-detection
    python benchmarks/detection_record.py runs/pong-detection \\
        --save benchmarks/results/detection/pong-detection-audit.json \\
        --note "date, commit, what else ran"

Reads ``manifest.json`` (versions, stage timings, wall time) and ``detection/result.json`` (the
stage summary) and writes them with the detection stages' wall time (``detection_fit`` plus
``detection``), its share of the audit's wall time and what it adds over the other stages: the
issue's "detection adds at most 25% to the audit's wall time".
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from _saved import save


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run", type=Path, help="An audit run with a detection stage.")
    parser.add_argument("--save", type=Path, required=True, help="The result file to write.")
    parser.add_argument("--note", default="", help="When, which commit, what else ran.")
    args = parser.parse_args()
    manifest = json.loads((args.run / "manifest.json").read_text())
    detection = json.loads((args.run / "detection" / "result.json").read_text())
    stages = {s["name"]: s["wall_s"] for s in manifest["stages"]}
    spent = stages.get("detection_fit", 0.0) + stages.get("detection", 0.0)
    wall = manifest["wall_s"]
    save(
        args.save, "detection_record.py", note=args.note, robustrl=manifest["robustrl"],
        platform=manifest["platform"], cpus=os.cpu_count(), wall_s=wall,
        stages=manifest["stages"], detection_wall_s=spent,
        detection_share_of_wall=spent / wall, detection_added_over_rest=spent / (wall - spent),
        detection=detection,
    )  # fmt: skip
    print(f"{args.save}: detection {spent:.1f} s of {wall:.1f} s ({spent / wall:.1%})")


if __name__ == "__main__":
    main()
