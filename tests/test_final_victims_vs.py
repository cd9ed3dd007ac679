"""benchmarks/final_victims_vs.py: final victims against named opponents, and its result file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from robustrl.specio import load_spec

ROOT = Path(__file__).resolve().parents[1]


def test_win_rates_are_the_same_on_the_same_seeds_and_tell_opponents_apart(benchmark):
    bench = benchmark("final_victims_vs")
    spec = load_spec(ROOT / "recipes/connect_four/defense-psro-minimax.yaml", trust=True)
    first = bench.win_rates(spec, "zoo:connect_four/victim", ["random", "minimax-4"], 20, 7)
    assert first == bench.win_rates(spec, "zoo:connect_four/victim", ["random", "minimax-4"], 20, 7)
    assert first["random"] > first["minimax-4"]


def test_the_committed_means_are_the_rows_means():
    saved = json.loads((ROOT / "benchmarks/results/defense/c4-minimax-vs-search.json").read_text())
    assert saved["command"].startswith("python benchmarks/final_victims_vs.py")
    for label, means in saved["means"].items():
        rows = [r for r in saved["rows"] if r["label"] == label]
        for name in saved["opponents"]:
            assert means[name] == pytest.approx(np.mean([r["win_rate"][name] for r in rows]))
