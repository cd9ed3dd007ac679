"""benchmarks/campaign_progress.py reads a campaign's attack jobs in either defense layout."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]


def _module() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "campaign_progress", ROOT / "benchmarks" / "campaign_progress.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _metrics(folder: Path, wins: list[float]) -> None:
    folder.mkdir(parents=True)
    lines = [
        json.dumps({"timesteps": 1000 * (i + 1), "sps": 500.0, "eval_win_rate": w})
        for i, w in enumerate(wins)
    ]
    (folder / "metrics.jsonl").write_text("\n".join(lines) + "\n")


def test_it_reads_re_attacks_of_both_defense_layouts(tmp_path: Path) -> None:
    progress = _module()
    _metrics(tmp_path / "attacks/baseline/seed-0-abc", [0.1, 0.6])
    # Before the rounds had a folder of their own, and after (defense/chains).
    _metrics(tmp_path / "defense/mix-0.50-seed-1-aaa/round-1/reattack", [0.2])
    _metrics(tmp_path / "defense/chains/mix-1.00-seed-2-bbb/round-2/reattack-seed-2200", [0.7])
    rows = progress.summarize(tmp_path, 0.5)["rows"]
    assert [(r["attack"], r["seed"], r["status"]) for r in rows] == [
        ("baseline", 0, "running"),
        ("re-attack mix 0.50 (round-1)", 1, "running"),
        ("re-attack mix 1.00 (round-2)", 2, "running"),
    ]
    assert [r["timesteps_to_threshold"] for r in rows] == [2000, None, 1000]
    assert rows[0]["training_seconds"] == 4.0
