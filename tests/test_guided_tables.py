"""benchmarks/guided_tables.py --pool: two runs of the same attacks on other seeds, pooled."""

from __future__ import annotations

import copy
import importlib.util
import json
from pathlib import Path
from typing import Any

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = json.loads((ROOT / "tests" / "fixtures" / "results-pong.json").read_text())


def _tables() -> Any:
    spec = importlib.util.spec_from_file_location(
        "guided_tables", ROOT / "benchmarks/guided_tables.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _shifted(attack: dict[str, Any], by: int) -> dict[str, Any]:
    """The attack result as if its seeds had been seed + ``by``."""
    out = copy.deepcopy(attack)
    out["seeds"] = [s + by for s in out["seeds"]]
    for name in ("curve", "timesteps_to_threshold"):
        out[name] = {str(int(k) + by): v for k, v in out[name].items()}
    out["final"]["per_seed"] = {str(int(k) + by): v for k, v in out["final"]["per_seed"].items()}
    for seed in out["per_seed"]:
        seed["seed"] += by
    out["versus_baseline"] = None  # recomputed by the pool
    return out


def _run(tmp: Path, name: str, by: int, **attack_changes: Any) -> tuple[Path, Path]:
    """A recipe and a run folder holding the fixture's attacks on seeds shifted by ``by``."""
    spec = copy.deepcopy(FIXTURE["manifest"]["spec"])
    for attack in spec["attacks"]:
        attack["seed"] += by
        attack.update(attack_changes)
    recipe = tmp / f"{name}.yaml"
    recipe.write_text(yaml.safe_dump(spec))
    run = tmp / name
    for attack in FIXTURE["attacks"]:
        folder = run / "attacks" / attack["label"]
        folder.mkdir(parents=True)
        (folder / "result.json").write_text(json.dumps(_shifted(attack, by)))
    return recipe, run


def test_pooled_runs_give_the_numbers_of_all_their_seeds(tmp_path: Path, capsys):
    tables = _tables()
    recipe, run = _run(tmp_path, "first", 0)
    other, more = _run(tmp_path, "more", 2)
    out = tmp_path / "pooled.json"
    assert (
        tables.main([str(recipe), str(run), "--pool", str(other), str(more), "--save", str(out)])
        == 0
    )
    saved = json.loads(out.read_text())
    baseline, guided = saved["attacks"]
    assert baseline["seeds"] == guided["seeds"] == [0, 1, 2, 3]
    rates = {a["label"]: list(a["final_win_rate"].values()) for a in saved["attacks"]}
    assert baseline["final_win_rate_across_seeds"]["mean"] == pytest.approx(
        sum(rates["baseline"]) / 4
    )
    paired = guided["versus_baseline"]["final_win_rate"]
    assert paired["n"] == 4
    differences = [g - b for g, b in zip(rates[guided["label"]], rates["baseline"], strict=True)]
    assert paired["per_seed"] == pytest.approx(
        dict(zip(["0", "1", "2", "3"], differences, strict=True))
    )
    assert "--pool" in saved["tables"] and saved["command"].count("robustrl attack") == 2
    assert "pooled with" in capsys.readouterr().out


def test_pooling_refuses_shared_seeds_and_other_settings(tmp_path: Path):
    tables = _tables()
    recipe, run = _run(tmp_path, "first", 0)
    with pytest.raises(SystemExit, match="both runs trained baseline seeds \\[0, 1\\]"):
        tables.main([str(recipe), str(run), "--pool", str(recipe), str(run)])
    longer, other = _run(tmp_path, "longer", 2, timesteps=4096)
    with pytest.raises(SystemExit, match="differs in more than its seeds"):
        tables.main([str(recipe), str(run), "--pool", str(longer), str(other)])
