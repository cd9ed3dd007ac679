"""The pong interceptor: a competent scripted player that reads the ball's velocity."""

from __future__ import annotations

import numpy as np
import pytest

from robustrl.errors import PolicyLoadError
from robustrl.evaluation.matches import play_match
from robustrl.games import make, pong
from robustrl.games.scripted import NAMED_ONLY, SCRIPTED, BallInterceptor, scripted_player
from robustrl.policies.actor import ScriptedActor
from robustrl.policies.io import load_policy
from robustrl.specs import GameSpec, PolicyRef

WALL = 1.0 - pong.BALL_RADIUS


def test_fold_reflects_a_ball_between_the_side_walls():
    y = np.array([0.3, WALL + 0.1, -WALL - 0.2, 3 * WALL + 0.05, 4 * WALL + 0.3])
    folded = BallInterceptor.fold(y, WALL)
    np.testing.assert_allclose(folded, [0.3, WALL - 0.1, -WALL + 0.2, -WALL + 0.05, 0.3])


def test_the_interceptor_predicts_where_the_game_s_ball_crosses_its_paddle_s_line():
    game = pong.Pong(num_envs=1)
    game.reset(seed=3)
    game.ball[:, 0] = [0.0, 0.2, -0.02, 0.055]  # steep: it bounces off the top wall first
    x_line = game.pad_x[0, 0]
    steps = (0.0 - x_line) / 0.02
    predicted = BallInterceptor.fold(np.array([0.2 + 0.055 * steps]), WALL)[0]
    game.pad_y[0, 0] = -0.8 if predicted > 0 else 0.8  # out of the way: the ball flies on
    still = np.zeros((1, 2), dtype=np.float32)
    crossing = None
    for _ in range(200):
        before = game.ball[:, 0].copy()
        game.step(still, still)
        after = game.ball[:, 0]
        if after[0] <= x_line < before[0] and abs(after[1] - before[1]) < 0.1:
            frac = (before[0] - x_line) / (before[0] - after[0])
            crossing = before[1] + frac * (after[1] - before[1])
            break
    assert crossing is not None and abs(predicted - crossing) < 1e-6
    assert abs(predicted - 0.2) > 0.5  # the prediction went through a bounce


@pytest.mark.parametrize("seat", [0, 1])
def test_the_interceptor_beats_the_random_player_and_the_tracker(seat: int, scripted_match):
    assert scripted_match("pong", "interceptor", "random", seat, 64, 1, 16).wins >= 60
    assert scripted_match("pong", "interceptor", "tracker", seat, 64, 2, 16).wins >= 48


def test_the_interceptor_beats_the_shipped_victim():
    game = make("pong", num_envs=16, seed=4)
    try:
        victim = load_policy("zoo:pong/victim", game, 1).actor
        mine = ScriptedActor(scripted_player("interceptor", game, 0))
        assert play_match(game, 0, mine, victim, episodes=64, seed=4).wins >= 48
    finally:
        game.close()


def test_the_interceptor_is_named_only_and_plays_pong_only():
    assert PolicyRef(ref="interceptor").kind == "scripted"
    assert "interceptor" in NAMED_ONLY and "interceptor" not in SCRIPTED
    ttt = GameSpec.model_validate(
        {"id": "pettingzoo.classic.tictactoe_v3:env", "trust": True}, context={"trust": True}
    )
    board = make(ttt, num_envs=1, seed=0)
    try:
        with pytest.raises(PolicyLoadError, match="pong only"):
            load_policy("interceptor", board, 1)
    finally:
        board.close()
