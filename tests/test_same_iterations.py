"""benchmarks/same_iterations.py: two runs of a job compared iteration by iteration."""

from __future__ import annotations

import json
from pathlib import Path


def _write(path: Path, rows: list[dict]) -> Path:
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return path


def _row(i: int, loss: float, sps: int, **extra) -> dict:
    return {"iteration": i, "timesteps": 100 * i, "pg_loss": loss, "sps": sps, **extra}


def test_speeds_differ_and_the_numbers_do_not(benchmark, tmp_path: Path, capsys):
    same = benchmark("same_iterations")
    a = _write(tmp_path / "a.jsonl", [_row(i, 0.1 * i, 500) for i in range(1, 6)])
    rows = [_row(i, 0.1 * i, 900, wall_s=3.0) for i in range(3, 8)]
    rows[1]["eval_win_rate"] = 0.4
    b = _write(tmp_path / "b.jsonl", rows)
    assert same.main([str(a), str(b), "--after", "2"]) == 1  # iteration 4: an evaluation in b only
    assert "eval_win_rate" in capsys.readouterr().out
    rows[1].pop("eval_win_rate")
    b = _write(tmp_path / "b.jsonl", rows)
    assert same.main([str(a), str(b), "--after", "2"]) == 0
    assert "SAME: iterations 3-5 (3, 0 with an evaluation)" in capsys.readouterr().out
    rows[2]["pg_loss"] = 0.5000001
    b = _write(tmp_path / "b.jsonl", rows)
    assert same.main([str(a), str(b)]) == 1
    assert "iteration 5: pg_loss" in capsys.readouterr().out
    assert same.main([str(a), str(b), "--after", "9"]) == 1  # nothing in both after 9
