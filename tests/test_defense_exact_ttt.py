"""benchmarks/defense_exact_ttt.py: the paired tables over defense seeds, and the docs page."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks/results/exact"


def _bench() -> Any:
    spec = importlib.util.spec_from_file_location(
        "defense_exact_ttt", ROOT / "benchmarks/defense_exact_ttt.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _measured(wins: dict[str, list[float]]) -> dict[str, Any]:
    bench = _bench()
    seeds = list(range(len(wins["control"])))
    defenses = []
    for key, label, method, mix in bench.DEFENSES:
        per_seed = {
            str(s): {
                "victim": f"{key}-{s}",
                "exact_win": w,
                "exact_tie": 0.0,
                "exact_loss": 1.0 - w,
                "rl_final_win_rate": w / 2,
                "rl_timesteps_to_50": [None if w < 0.6 else 8192],
                "generalization_retained": 1.0,
            }
            for s, w in zip(seeds, wins[key], strict=True)
        }
        defenses.append(
            {
                "key": key,
                "label": label,
                "method": method,
                "mix": mix,
                "budget": 65_536,
                "per_seed": per_seed,
            }
        )
    original = {"victim": "zoo", "exact_win": 0.9, "exact_tie": 0.0, "exact_loss": 0.1}
    return {"original": original, "defenses": defenses, "seeds": seeds}


def test_paired_differences_are_per_seed_and_lower_is_better_for_the_defender():
    bench = _bench()
    result = bench.summarize(
        _measured(
            {
                "control": [0.8, 0.7, 0.75, 0.8],
                "population": [0.5, 0.45, 0.55, 0.5],
                "psro": [0.8, 0.5, 0.6, 0.9],
            }
        )
    )
    by = {(p["method"], p["baseline"]): p["difference"] for p in result["paired_exact_win"]}
    assert set(by) == set(bench.COMPARISONS)
    pop = by[("population", "control")]
    assert pop["per_seed"] == pytest.approx({"0": -0.3, "1": -0.25, "2": -0.2, "3": -0.3})
    assert pop["n"] == 4 and pop["better"] == 4 and pop["verdict"] == "better"
    assert by[("control", "original")]["mean"] == pytest.approx(0.7625 - 0.9)
    assert by[("psro", "control")]["verdict"].startswith("not distinguishable")
    control = result["defenses"][0]["across_seeds"]
    assert control["exact_win"]["mean"] == pytest.approx(0.7625)
    assert control["rl_timesteps_to_50"] == {
        "median": 8192.0,
        "kind": "reached",
        "not_reached": 0,
        "n": 4,
    }
    tables = bench.markdown_tables(result)
    assert tables.count("\n\n") == 2
    assert "| PFSP mix 0.5 − control (mix 0.0) | 4 | -0.263 [" in tables
    assert "lower (better)" in tables and "| 3 | 0.800 (0.400)" in tables


def test_one_seed_gives_no_interval_and_no_verdict():
    bench = _bench()
    result = bench.summarize(_measured({"control": [0.8], "population": [0.5], "psro": [0.6]}))
    diff = result["paired_exact_win"][0]["difference"]
    assert diff["ci"] is None and diff["verdict"].startswith("not distinguishable")
    assert "not distinguishable" in bench.markdown_tables(result)


def test_the_docs_tables_are_the_result_files():
    bench = _bench()
    page = (ROOT / "docs/experiments/exact-best-response.md").read_text()
    names = (
        "ttt-defense-seeds.json",
        "ttt-defense-confirm.json",
        "ttt-exact-oracle.json",
        "ttt-exact-oracle-confirm.json",
        "ttt-exact-oracle-10.json",
        "ttt-exact-oracle-10-confirm.json",
        "ttt-exact-oracle-random.json",
        "ttt-exact-oracle-random-confirm.json",
        "ttt-exact-oracle-mixture.json",
        "ttt-exact-oracle-mixture-confirm.json",
        "ttt-exact-oracle-mixture-10.json",
        "ttt-exact-oracle-mixture-10-confirm.json",
    )
    perfect = ("seeds", "confirm", "long", "long-confirm", "8", "8-confirm", "10", "10-confirm")
    for name in (*names, *(f"ttt-perfect-{p}.json" for p in perfect)):
        result = json.loads((RESULTS / name).read_text())
        assert result["table"] == bench.markdown_tables(result)
        assert bench.markdown_tables(result) in page


def test_versus_pairs_each_defense_with_another_file_by_seed():
    bench = _bench()
    mine = bench.summarize(
        _measured({"control": [0.1, 0.2, 0.1, 0.2], "population": [0.5] * 4, "psro": [0.6] * 4})
    )
    theirs = bench.summarize(
        _measured({"control": [0.8, 0.7, 0.9, 0.8], "population": [0.5] * 4, "psro": [0.5] * 4})
    )
    found = {p["defense"]: p["difference"] for p in bench.versus(mine, theirs)}
    assert found["control"]["mean"] == pytest.approx(-0.65)
    assert found["control"]["verdict"].startswith("better")
    assert found["population"]["mean"] == 0.0
    assert found["psro"]["mean"] == pytest.approx(0.1)
    mine["versus"] = {"file": "other.json", "paired_exact_win": bench.versus(mine, theirs)}
    assert "this run minus `other.json`" in bench.markdown_tables(mine)
    theirs["seeds"] = [9, 8, 7, 6]
    with pytest.raises(SystemExit, match="seeds"):
        bench.versus(mine, theirs)


def test_a_subset_of_defenses_compares_only_what_it_measured(capsys):
    bench = _bench()
    measured = _measured({"control": [0.2, 0.1], "population": [0.5] * 2, "psro": [0.6] * 2})
    measured["defenses"] = [d for d in measured["defenses"] if d["key"] == "control"]
    result = bench.summarize(measured)
    assert {(p["method"], p["baseline"]) for p in result["paired_exact_win"]} == {
        ("control", "original")
    }
    everything = bench.summarize(
        _measured({"control": [0.4, 0.3], "population": [0.5] * 2, "psro": [0.6] * 2})
    )
    found = {p["defense"]: p["difference"]["mean"] for p in bench.versus(result, everything)}
    assert found == {"control": pytest.approx(-0.2)}
    with pytest.raises(SystemExit):
        bench.main(["--defenses", "control,nash", "--out", "x", "--save", "y"])
    assert "--defenses: expected some of control, population, psro" in capsys.readouterr().err


def test_differences_below_a_millionth_are_equal_not_lower():
    bench = _bench()
    mine = bench.summarize(
        _measured({"control": [0.15, 0.2, 0.1, 0.12], "population": [0.5] * 4, "psro": [0.6] * 4})
    )
    same = bench.summarize(
        _measured(
            {
                "control": [0.15 + 3e-9, 0.2 + 1e-9, 0.1 + 2e-10, 0.12 + 5e-9],
                "population": [0.5] * 4,
                "psro": [0.6] * 4,
            }
        )
    )
    control = {p["defense"]: p["difference"] for p in bench.versus(mine, same)}["control"]
    assert control["equal"] == 4 and control["verdict"].startswith("not distinguishable")


def test_the_exact_attack_and_its_tables():
    bench = _bench()
    for ship in ("distilled", "mixture"):
        spec = bench.audit_spec(
            "psro", [0.5], 4096, 2, 0, 1, ("random",), attack="exact", ship=ship
        )
        assert spec.attacks[0].method == "exact" and spec.defense.ship == ship
    result = bench.summarize(
        _measured({"control": [0.2, 0.1], "population": [0.5] * 2, "psro": [0.6] * 2})
    )
    assert "RL re-attack" in bench.markdown_tables(result)
    result["settings"] = {"attack": "exact"}
    tables = bench.markdown_tables(result)
    assert "exact re-attack, played" in tables and "played / exact" in tables
    assert "belief-state" not in tables
    # PSRO shipping mixtures: each round's board-Markov and belief-state values, per seed.
    psro = next(d for d in result["defenses"] if d["key"] == "psro")
    psro["per_seed"]["0"]["round_best_responses"] = [
        {"round": 1, "exact_win": 0.5, "belief_exact_win": 0.5},
        {"round": 2, "exact_win": 0.25, "belief_exact_win": 0.375},
    ]
    tables = bench.markdown_tables(result)
    assert "| 0 | 2 | 0.500, 0.250 | 0.500, 0.375 | 0.1250 |" in tables
    assert "| 1 | 0 |  |  | 0.0000 |" in tables
