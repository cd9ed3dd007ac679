"""benchmarks/gym_compete_tables.py: the fast profile beside the faithful one."""

from __future__ import annotations

import pytest

from robustrl.evaluation.stats import wilson_interval


def test_the_difference_interval_is_newcombes(benchmark):
    """Newcombe (1998), example (a): 56/70 - 48/80 = 0.200, method 10: 0.0524 to 0.3339."""
    tables = benchmark("gym_compete_tables")
    first = (48 / 80, *wilson_interval(48, 80))
    second = (56 / 70, *wilson_interval(56, 70))
    low, high = tables.difference_interval(first, second)
    assert low == pytest.approx(0.0524, abs=1e-4) and high == pytest.approx(0.3339, abs=1e-4)


def _row(physics: str, seed: int, wins: int, memory: bool = False) -> dict:
    row = {
        "game": "gym_compete/you_shall_not_pass",
        "physics": {"physics": physics},
        "opponent": "zoo blocker",
        "opponent_ref": "zoo:gym_compete/you_shall_not_pass/blocker-v1",
        "actions": "sampling",
        "seed": seed,
        "episodes": 100,
        "win_rate": wins / 100,
        "win_rate_ci": list(wilson_interval(wins, 100)),
        "tie_rate": 0.0,
    }
    if memory:
        row["memory"] = "zeroed before every step"
    return row


def test_the_profiles_table_pairs_rows_of_the_same_seed_only(benchmark):
    tables = benchmark("gym_compete_tables")
    data = {
        "runner": "zoo:gym_compete/you_shall_not_pass/runner-v1",
        "game": "gym_compete/you_shall_not_pass",
        "rows": [
            _row("faithful", 1, 50),
            _row("faithful", 2, 60, memory=True),  # memoryless: not a faithful twin
            _row("fast", 1, 40),
            _row("fast", 2, 70),  # its seed has no faithful row
        ],
    }
    lines = tables.profiles_table(data).splitlines()
    assert len(lines) == 3
    assert "| 50.0% | 40.0% | -10.0% [" in lines[2]


def test_the_fidelity_page_holds_the_tables_of_the_committed_result_files(benchmark):
    """docs/experiments/zoo-fidelity.md between its markers is what the tables script makes of
    the result files (rerun ``python benchmarks/gym_compete_tables.py --write ...``)."""
    from pathlib import Path

    tables = benchmark("gym_compete_tables")
    page = (Path(__file__).resolve().parents[1] / "docs/experiments/zoo-fidelity.md").read_text()
    block = page.split(tables.BEGIN, 1)[1].split(tables.END, 1)[0]
    assert block.strip() == tables.tables().strip()
