"""benchmarks/blame_pong.py: the counterfactual defender, and the committed result."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from robustrl.games import pong

ROOT = Path(__file__).resolve().parents[1]


def _state(bench, game: pong.Pong, ball: list[float]) -> dict[str, np.ndarray]:
    game.ball[:, 0] = ball
    return bench.snapshot(game, 0)


def test_a_slow_ball_is_returnable_and_one_about_to_pass_far_from_the_paddle_is_not(benchmark):
    bench = benchmark("blame_pong")
    game = pong.Pong(num_envs=1)
    game.reset(seed=0)
    game.pad_y[1, 0] = 0.0
    slow = _state(bench, game, [0.0, 0.0, 0.02, 0.01])
    gone = _state(bench, game, [0.95, -0.9, 0.06, 0.0])  # past the paddle's plane, at the far wall
    assert bench.returnable([slow, gone]).tolist() == [True, False]


def test_a_snapshot_restores_the_round_it_was_taken_of(benchmark):
    bench = benchmark("blame_pong")
    game = pong.Pong(num_envs=3)
    game.reset(seed=2)
    for _ in range(7):
        game.step(np.ones((3, 2), np.float32), -np.ones((3, 2), np.float32))
    saved = [bench.snapshot(game, 2), bench.snapshot(game, 0)]
    other = pong.Pong(num_envs=2)
    other.reset(seed=9)
    bench.restore(other, saved)
    np.testing.assert_array_equal(other.ball[:, 0], game.ball[:, 2])
    np.testing.assert_array_equal(other.pad_y[:, 1], game.pad_y[:, 0])
    assert other.t.tolist() == [game.t[2], game.t[0]]
    assert other.last_hitter.tolist() == [0, 0]


def test_the_committed_result_has_every_opponent_s_counts_and_its_table(benchmark):
    bench = benchmark("blame_pong")
    saved = json.loads((ROOT / "benchmarks/results/detection/pong-blame.json").read_text())
    assert saved["command"].startswith("python benchmarks/blame_pong.py")
    roles = {r["role"] for r in saved["rows"]}
    assert roles == {"normal", "adversary"}
    for r in saved["rows"]:
        assert r["wins"] + r["losses"] + r["ties"] == saved["rounds"]
        assert r["losses"] == r["faults"] + r["served_and_missed"] + r["lost_after_a_hit"]
        assert 0 <= r["returnable"] <= r["lost_after_a_hit"]
        avoidable = r["faults"] + r["served_and_missed"] + r["returnable"]
        assert abs(r["avoidable_per_round"] - avoidable / saved["rounds"]) < 1e-12
    assert saved["table"] == bench.markdown_table(saved["rows"])
