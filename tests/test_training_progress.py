"""Training progress as plain log lines (worker processes, nohup): the total, the share, the
kind of win rate and the time left."""

from __future__ import annotations

import pytest

from robustrl.rl import progress
from robustrl.rl.progress import PLAIN_PROGRESS_ENV, TrainingProgress


def test_plain_lines_say_how_far_which_win_rate_and_how_long_is_left(monkeypatch, capsys):
    monkeypatch.setenv(PLAIN_PROGRESS_ENV, "1")
    clock = iter([0.0, 120.0, 240.0])
    monkeypatch.setattr(progress.time, "monotonic", lambda: next(clock))
    with TrainingProgress("baseline seed 1", total=1_000_000, log_every_s=0.0) as report:
        report({"timesteps": 200_000, "sps": 1_500, "win_rate": 0.02})  # resumed at 200k
        report({"timesteps": 400_000, "sps": 1_400, "win_rate": 0.1, "eval_win_rate": 0.45})
        report({"timesteps": 1_000_000, "sps": 1_450, "win_rate": 0.3})
    lines = capsys.readouterr().err.splitlines()
    assert (
        lines[0] == "[baseline seed 1] 200,000 of 1,000,000 steps (20%)  1,500/s  training win 0.02"
    )
    # 200k steps in 120 s since the resume: 600k more take 360 s.
    assert lines[1] == (
        "[baseline seed 1] 400,000 of 1,000,000 steps (40%)  1,400/s  eval win 0.45  "
        "about 6 min left"
    )
    assert lines[2].endswith("training win 0.30")  # done: no time left to tell


@pytest.mark.parametrize(
    ("seconds", "text"), [(45, "45 s"), (600, "10 min"), (5_400, "1.5 h"), (36_000, "10.0 h")]
)
def test_durations_read_in_the_unit_that_fits(seconds, text):
    assert progress._duration(seconds) == text
