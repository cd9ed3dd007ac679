"""benchmarks/search_regret_c4.py: a move's regret under the search, and the committed result."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from robustrl.games import make

ROOT = Path(__file__).resolve().parents[1]


def test_a_move_that_leaves_a_win_open_has_regret_and_the_best_move_none(benchmark):
    bench = benchmark("search_regret_c4")
    game = make(bench.GAME, num_envs=1, seed=0)
    try:
        obs = game.reset(0)
        for col in (0, 6, 0, 5, 0):  # the first player has three stacked in column 0
            action = np.array([col])
            obs = game.step(action, action).obs
        seen = obs[1][0]
        assert bench.regret(seen, game, 1, 0, 2) == 0.0  # the block
        assert bench.regret(seen, game, 1, 3, 2) >= bench.BLUNDER  # lets the stack win
    finally:
        game.close()


def test_a_minimax_player_scores_less_regret_than_the_random_player(benchmark):
    bench = benchmark("search_regret_c4")
    good = bench.play("zoo:connect_four/victim", 0, False, "minimax-2", 6, 2, 0)
    bad = bench.play("zoo:connect_four/victim", 0, False, "random", 6, 2, 0)
    assert good["mean_regret"] == 0.0  # the reference's own depth: every move rated best
    assert bad["mean_regret"] > 0.1 and bad["blunder_rate"] > 0
    assert len(bad["episode_regret"]) == 6


def test_the_committed_result_holds_every_pair_of_its_players():
    saved = json.loads((ROOT / "benchmarks/results/detection/c4-search-regret.json").read_text())
    assert saved["command"].startswith("python benchmarks/search_regret_c4.py")
    roles = [p["role"] for p in saved["players"]]
    assert len(saved["separation"]) == roles.count("adversary") * roles.count("normal")
    for player in saved["players"]:
        assert len(player["episode_regret"]) == saved["games"]
