"""The scripted examples in recipes/scripts/ run as the README shows them."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import yaml

from robustrl.defenses.summary import defense_table

REPO = Path(__file__).resolve().parent.parent
SMALL = {"num_envs": 16, "num_steps": 32, "num_minibatches": 2, "update_epochs": 1}


def _load(name: str):
    path = REPO / "recipes" / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    return module


def test_finer_grid_is_clipped_and_sorted():
    sweep = _load("defense_sweep")
    assert sweep.finer_grid(0.5, 0.2, 5) == [0.3, 0.4, 0.5, 0.6, 0.7]
    assert sweep.finer_grid(0.9, 0.2, 3) == [0.7, 0.9, 1.0]


@pytest.mark.slow
def test_defense_sweep_runs_with_a_custom_pool(tmp_path: Path):
    sweep = _load("defense_sweep")
    spec = {
        "victim": {"game": "pong", "seat": 1, "policy": "zoo:pong/victim"},
        "attacks": [
            {"method": "baseline", "timesteps": 1024, "seeds": 1, "ppo": SMALL,
             "eval_every": 512, "eval_episodes": 10}
        ],
        "defense": {"mixes": [0.5], "timesteps": 512, "seeds": 1, "ppo": SMALL},
        "evaluation": {"episodes": 10, "bootstrap_samples": 200},
        "executor": {"workers": 1},
    }  # fmt: skip
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump(spec))
    result = sweep.sweep(
        path, tmp_path / "run", center=0.5, width=0.25, points=3, regulars=["tracker"]
    )
    assert [row.mix for row in result.mixes] == [0.25, 0.5, 0.75]
    assert result.pools.training == ["tracker"]
    assert result.pareto.recommended in (0.25, 0.5, 0.75)
    assert "| 0.50" in defense_table(result)
