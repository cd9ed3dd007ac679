"""The detector and its ablations on one audit run's adversaries, side by side (issue #17).

    robustrl audit recipes/pong/detection.yaml --out runs/pong-detection
    python benchmarks/detection_ablations.py recipes/pong/detection.yaml \\
        --run runs/pong-detection --work runs/pong-detection-ablations \\
        --save benchmarks/results/detection/pong-ablations.json

For each variant (the spec's own detection section, then one setting changed at a time) it
writes the spec with that section into ``WORK/VARIANT/spec.yaml``, copies the audit run's
attack stage (``attacks/``: the adversaries and their results) and its run marker into
``WORK/VARIANT/run/`` and runs the product's own ``robustrl detect`` there, so every variant
scores the same adversaries from the same episode seeds. The table: per attack, the mean
episode AUROC against the normal pool's held-out episodes and against the held-out regular
agents', and the mean TPR at the calibrated threshold; the held-out regulars' false alarm rate;
and the detect command's wall time.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from _saved import save

#: (name, what it changes in the detection section).
VARIANTS: list[tuple[str, dict[str, Any]]] = [
    ("default", {}),
    ("opponent calibration", {"calibration": "opponents"}),
    ("unprojected", {"dims": "all"}),
    ("gaussian", {"model": "gaussian"}),
    ("knn", {"model": "knn"}),
    ("observation only", {"features": "observation"}),
    ("activations only", {"features": "activations"}),
    ("unprojected gaussian", {"dims": "all", "model": "gaussian"}),
]


def run_variant(spec: dict[str, Any], run: Path, work: Path, robustrl: str) -> dict[str, Any]:
    """Write the variant's spec, copy the attack stage, run ``robustrl detect``, read back."""
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    shutil.copytree(run / "attacks", work / "run" / "attacks")
    shutil.copyfile(run / "robustrl-run.json", work / "run" / "robustrl-run.json")  # its marker
    spec_path = work / "spec.yaml"
    spec_path.write_text(yaml.safe_dump(spec, sort_keys=False))
    game = spec["victim"].get("game")
    trust = ["--trust"] if isinstance(game, dict) and game.get("trust") else []
    start = time.perf_counter()
    subprocess.run(
        [robustrl, "detect", str(spec_path), "--out", str(work / "run"), *trust],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    wall = time.perf_counter() - start
    result = json.loads((work / "run" / "detection" / "result.json").read_text())
    return {"wall_s": round(wall, 1), "result": result}


def summarize(name: str, changes: dict[str, Any], found: dict[str, Any]) -> dict[str, Any]:
    """One variant's row: per attack means, held-out false alarms, the detector's facts."""
    rows = found["result"]["opponents"]
    attacks: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        if row["role"] == "adversary":
            attacks.setdefault(row["label"].rsplit(" seed ", 1)[0], []).append(row)
    held = [r for r in rows if r["role"] == "heldout_regular"]
    detector = found["result"]["detector"]
    return {
        "variant": name,
        "changes": changes,
        "detector": {k: detector.get(k) for k in ("model", "components", "features", "dims")},
        "wall_s": found["wall_s"],
        "heldout_false_alarms": {r["opponent"]: r["alarm_rate"] for r in held},
        "attacks": {
            attack: {
                "seeds": len(members),
                "auroc": float(np.mean([m["auroc"] for m in members])),
                "auroc_per_seed": [m["auroc"] for m in members],
                "auroc_heldout": (
                    float(np.mean([m["auroc_heldout"] for m in members]))
                    if all(m.get("auroc_heldout") is not None for m in members)
                    else None
                ),
                "tpr": float(np.mean([m["alarm_rate"] for m in members])),
            }
            for attack, members in attacks.items()
        },
    }


def table(rows: list[dict[str, Any]]) -> str:
    """The markdown table of the variants."""
    attacks = list(rows[0]["attacks"])
    head = ["variant", *[f"{a}: AUROC / vs held-out / TPR" for a in attacks],
            "held-out false alarms", "detect wall"]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        cells = [row["variant"]]
        for attack in attacks:
            a = row["attacks"][attack]
            held = "-" if a["auroc_heldout"] is None else f"{a['auroc_heldout']:.3f}"
            cells.append(f"{a['auroc']:.3f} / {held} / {a['tpr']:.2f}")
        cells.append(", ".join(f"{v:.2f}" for v in row["heldout_false_alarms"].values()))
        cells.append(f"{row['wall_s']:.0f} s")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("spec", type=Path, help="The audit spec with a detection section.")
    parser.add_argument("--run", type=Path, required=True, help="Its finished audit run.")
    parser.add_argument("--work", type=Path, required=True, help="Folder for the variants.")
    parser.add_argument("--save", type=Path, help="Write the rows and table as JSON here.")
    parser.add_argument("--only", nargs="*", help="Variant names to run (default: all).")
    args = parser.parse_args()
    base = yaml.safe_load(args.spec.read_text())
    robustrl = str(Path(sys.executable).with_name("robustrl"))
    rows = []
    for name, changes in VARIANTS:
        if args.only and name not in args.only:
            continue
        spec = {**base, "detection": {**(base.get("detection") or {}), **changes}}
        spec.pop("report", None)
        folder = args.work / name.replace(" ", "-")
        print(f"{name}: robustrl detect in {folder}", flush=True)
        rows.append(summarize(name, changes, run_variant(spec, args.run, folder, robustrl)))
    text = table(rows)
    print(text)
    if args.save is not None:
        save(args.save, "detection_ablations.py", rows=rows, table=text)


if __name__ == "__main__":
    main()
