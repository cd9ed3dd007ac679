"""benchmarks/defense_tables.py: the defense study table from saved tables and runs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest


def test_a_saved_table_is_reread_with_the_aim_against_the_original(repo: Path, tmp_path: Path):
    saved = repo / "benchmarks" / "results" / "defense" / "pong-population.json"
    out, plot = tmp_path / "again.json", tmp_path / "curves.svg"
    done = subprocess.run(
        [sys.executable, str(repo / "benchmarks" / "defense_tables.py"), f"saved={saved}",
         "--reference", "population:0.0", "--save", str(out), "--plot", str(plot)],
        capture_output=True, text=True, check=False, cwd=repo,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    before, after = json.loads(saved.read_text()), json.loads(out.read_text())
    assert after["aim"] == {"ratio": 3.0, "kept": 0.95}
    rows = {(r["label"], r["mix"]): r for r in after["rows"]}
    pfsp = rows["population", 0.5]
    # The median 544,768 against the original's 401,408: 1.36x, short of 3x.
    assert pfsp["aim"]["ratio"] == pytest.approx(544_768 / 401_408)
    assert pfsp["aim"]["ratio_kind"] == "exact" and pfsp["aim"]["met"] is False
    # Half the single-round mix 0.5's re-attacks never reached 50%: a lower bound below 3x,
    # at enough generalization kept, cannot decide the aim.
    single = rows["controls", 0.5]
    assert single["aim"]["ratio_kind"] == "lower_bound" and single["aim"]["met"] is None
    # The paired differences are recomputed from the saved per-seed values, as first measured.
    for old in before["rows"]:
        new = rows[old["label"], old["mix"]]
        if "versus_reference" in old:
            mine, theirs = new["versus_reference"], old["versus_reference"]
            assert mine["final_win_rate"]["mean"] == pytest.approx(theirs["final_win_rate"]["mean"])
    assert plot.read_text().lstrip().startswith("<?xml") and "Re-attack cost" in plot.read_text()
