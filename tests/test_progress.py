"""The stage display reads each job's progress from its metrics files."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from robustrl.audit.progress import StageDisplay, WatchedJob, job_status


def _write(path: Path, lines: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(json.dumps(line) + "\n" for line in lines) + '{"partial": ')


def test_job_status_sums_the_runs_of_a_job_and_reads_the_newest(tmp_path: Path):
    job = WatchedJob("defense mix 0.50 seed 0", tmp_path, total=3000)
    assert job_status(job) == {"timesteps": 0, "sps": None, "win_rate": None}
    train = tmp_path / "round-1" / "train" / "metrics.jsonl"
    _write(train, [{"timesteps": 500, "sps": 10, "win_rate": 0.1},
                   {"timesteps": 1000, "sps": 20, "win_rate": 0.2}])  # fmt: skip
    reattack = tmp_path / "round-1" / "reattack" / "metrics.jsonl"
    _write(reattack, [{"timesteps": 700, "sps": 30, "eval_win_rate": 0.4, "win_rate": 0.3}])
    old = time.time() - 60
    os.utime(train, (old, old))
    status = job_status(job)
    assert status == {"timesteps": 1700, "sps": 30, "win_rate": 0.4}
    _write(train, [{"timesteps": 5000, "sps": 1}])
    assert job_status(job)["timesteps"] == 3000  # never past the total


def test_the_display_stays_off_without_a_terminal(tmp_path: Path):
    with StageDisplay("attacks", [WatchedJob("a", tmp_path, 10)]) as display:
        assert not display.live  # pytest captures stderr: no terminal
        display.finished("a")
    assert display.done == {"a": "done"}
