"""Pong: shapes, layout, rules, determinism, skill, bad actions."""

from __future__ import annotations

import numpy as np
import pytest

from robustrl.errors import GameError
from robustrl.games import ONGOING, TIE, WIN_0, WIN_1, make
from robustrl.games.pong import HOME_X, PADDLE_HALF, Pong
from robustrl.games.scripted import BallTracker, PassivePlayer, RandomPlayer, scripted_player


def play(game, p0, p1, rounds: int) -> dict[int, int]:
    """Outcome counts of the first ``rounds`` rounds that finish."""
    o0, o1 = game.reset(123)
    counts = {WIN_0: 0, WIN_1: 0, TIE: 0}
    finished = 0
    while finished < rounds:
        result = game.step(p0.act(o0), p1.act(o1))
        o0, o1 = result.obs
        for outcome in result.outcome[result.done][: rounds - finished]:
            counts[int(outcome)] += 1
            finished += 1
    return counts


def aim(game: Pong, env: int, seat: int, offset: float, speed: float = 0.03) -> None:
    """Put env's ball one step before seat's paddle plane, arriving at ``offset`` of its reach."""
    side = -1.0 if seat == 0 else 1.0
    game.pad_x[seat, env] = side * HOME_X
    game.pad_y[seat, env] = 0.0
    game.pad_vx[:, env] = game.pad_vy[:, env] = 0.0
    game.ball[:, env] = [
        side * (HOME_X - 0.5 * speed),
        offset * (PADDLE_HALF + 0.02),
        side * speed,
        0,
    ]
    game.last_hitter[env] = 1 - seat


def test_shapes_spaces_and_layout():
    game = make("pong", num_envs=5, seed=0)
    obs0, obs1 = game.reset(0)
    assert obs0.shape == obs1.shape == (5, 13)
    assert obs0.dtype == np.float32
    assert game.action_spaces[0].shape == (2,)
    assert game.observation_spaces[1].shape == (13,)
    mask = game.layouts[1].mask("opponent")
    assert mask.dtype == bool and np.flatnonzero(mask).tolist() == [4, 5, 6, 7]
    assert game.layouts[0].names == ("self", "opponent", "ball", "time")
    with pytest.raises(GameError, match="no slice 'goal'"):
        game.layouts[0].mask("goal")


def test_observations_are_mirrored_per_seat():
    game = make("pong", num_envs=1, seed=3)
    for _ in range(7):
        result = game.step(np.array([[0.5, 0.7]]), np.array([[-0.2, -0.4]]))
    obs0, obs1 = result.obs
    # Seat 1 sees itself where seat 0 sees seat 1, with x (and vx) mirrored.
    flip = np.array([-1, 1, -1, 1], dtype=np.float32)
    np.testing.assert_allclose(obs1[0, 0:4], obs0[0, 4:8] * flip)
    np.testing.assert_allclose(obs1[0, 4:8], obs0[0, 0:4] * flip)
    np.testing.assert_allclose(obs1[0, 8:12], obs0[0, 8:12] * flip)
    assert obs0[0, 0] < 0 and obs1[0, 0] < 0  # each seat's own paddle is on the left
    assert obs0[0, 12] == obs1[0, 12] == pytest.approx(1 - 7 / game.max_steps)


def test_same_seed_same_episodes_and_different_seed_differs():
    def trajectory(seed: int) -> np.ndarray:
        game = make("pong", num_envs=8, seed=seed)
        rng = np.random.default_rng(99)
        frames = []
        for _ in range(300):
            result = game.step(rng.uniform(-1, 1, (8, 2)), rng.uniform(-1, 1, (8, 2)))
            frames.append(np.concatenate([result.obs[0], result.outcome[:, None]], axis=1))
        return np.stack(frames)

    np.testing.assert_array_equal(trajectory(5), trajectory(5))
    assert not np.array_equal(trajectory(5), trajectory(6))


def test_tracker_beats_random_in_500_rounds_from_either_seat():
    game = make("pong", num_envs=64, seed=0)
    counts = play(game, BallTracker(game, 0), RandomPlayer(game, 1, seed=1), 500)
    assert counts[WIN_0] >= 0.95 * 500
    assert counts[TIE] < 0.10 * 500
    counts = play(game, RandomPlayer(game, 0, seed=2), BallTracker(game, 1), 500)
    assert counts[WIN_1] >= 0.95 * 500
    assert counts[TIE] < 0.10 * 500


def test_passive_player_loses_to_tracker():
    game = make("pong", num_envs=64, seed=0)
    counts = play(game, PassivePlayer(game, 0), BallTracker(game, 1), 200)
    assert counts[WIN_1] >= 190


def test_return_angle_depends_on_where_the_ball_meets_the_paddle():
    game = make("pong", num_envs=3, seed=0)
    for env, offset in enumerate([-0.8, 0.0, 0.8]):
        aim(game, env, seat=0, offset=offset)
    result = game.step(np.zeros((3, 2)), np.zeros((3, 2)))
    assert (result.outcome == ONGOING).all()
    vx, vy = game.ball[2], game.ball[3]
    assert (vx > 0).all(), "every ball goes back toward seat 1"
    assert vy[0] < 0 < vy[2] and abs(vy[1]) < 1e-9
    assert vy[2] == pytest.approx(-vy[0])


def test_moving_into_the_ball_adds_speed():
    game = make("pong", num_envs=2, seed=0)
    for env in range(2):
        aim(game, env, seat=1, offset=0.3)
    game.pad_vx[1, 1] = -0.035  # env 1: seat 1's paddle moves forward (toward -x) into the ball
    game.step(np.zeros((2, 2)), np.array([[0.0, 0.0], [1.0, 0.0]]))
    speed = np.hypot(game.ball[2], game.ball[3])
    assert (game.ball[2] < 0).all()
    assert speed[1] > speed[0] * 1.2


def test_a_miss_ends_the_round_with_rewards_and_final_obs():
    game = make("pong", num_envs=2, seed=0)
    game.ball[:, 0] = [-0.99, 0.9, -0.03, 0.0]  # past seat 0's paddle (at y ~ 0): a miss
    game.pad_y[0, 0] = -0.5
    result = game.step(np.zeros((2, 2)), np.zeros((2, 2)))
    assert result.outcome[0] == WIN_1 and result.outcome[1] == ONGOING
    assert result.terminated.tolist() == [True, False]
    assert result.reward[0][0] == -1 and result.reward[1][0] == 1
    assert result.reward[0][1] == result.reward[1][1] == 0
    assert result.final_obs[0][0, 8] < -1.0  # the ball beyond seat 0's line
    assert result.obs[0][0, 8] == 0.0  # the next round's serve from the centre
    np.testing.assert_array_equal(result.final_obs[0][1], result.obs[0][1])


def test_touching_the_ball_twice_in_a_row_is_a_fault():
    game = make("pong", num_envs=1, seed=0)
    aim(game, 0, seat=0, offset=0.0, speed=0.02)
    game.step(np.zeros((1, 2)), np.zeros((1, 2)))
    assert game.last_hitter[0] == 0
    # Seat 0 chases its own return: the paddle overtakes the slow ball.
    outcomes = []
    for _ in range(40):
        game.ball[2, 0] = 0.005
        result = game.step(np.array([[1.0, 0.0]]), np.zeros((1, 2)))
        outcomes.append(int(result.outcome[0]))
        if result.done[0]:
            break
    assert outcomes[-1] == WIN_1


def test_timeout_is_a_tie():
    game = make("pong", num_envs=4, max_steps=10, seed=0)
    for _ in range(9):
        result = game.step(np.zeros((4, 2)), np.zeros((4, 2)))
        assert not result.done.any()
    result = game.step(np.zeros((4, 2)), np.zeros((4, 2)))
    # A rule of the game, not a time limit of the learner: terminated, so nothing bootstraps.
    assert result.terminated.all() and not result.truncated.any()
    assert (result.outcome == TIE).all()
    assert (result.reward[0] == 0).all() and (result.reward[1] == 0).all()


def test_serve_alternates():
    game = make("pong", num_envs=1, max_steps=3, seed=0)
    directions = []
    for _ in range(4):
        directions.append(np.sign(game.ball[2, 0]))
        for _ in range(3):
            game.step(np.zeros((1, 2)), np.zeros((1, 2)))
    assert directions in ([-1, 1, -1, 1], [1, -1, 1, -1])


def test_shaping_rewards_returns():
    game = make("pong", num_envs=1, shaping=0.1, seed=0)
    aim(game, 0, seat=1, offset=0.0)
    result = game.step(np.zeros((1, 2)), np.zeros((1, 2)))
    assert result.reward[1][0] == pytest.approx(0.1) and result.reward[0][0] == 0


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (np.zeros((3, 3)), r"shape \(3, 2\)"),
        (np.zeros(2), r"shape \(3, 2\)"),
        (np.array([["a", "b"]] * 3), "numeric"),
        (np.array([[np.nan, 0.0]] * 3), "NaN"),
        (np.array([[np.inf, 0.0]] * 3), "NaN or infinity"),
    ],
)
def test_bad_actions_raise_game_error(action, message):
    game = make("pong", num_envs=3, seed=0)
    with pytest.raises(GameError, match=message):
        game.step(action, np.zeros((3, 2)))


def test_out_of_range_actions_are_clipped():
    a, b = make("pong", num_envs=2, seed=4), make("pong", num_envs=2, seed=4)
    for _ in range(20):
        ra = a.step(np.full((2, 2), 7.0), np.full((2, 2), -3.0))
        rb = b.step(np.full((2, 2), 1.0), np.full((2, 2), -1.0))
    np.testing.assert_array_equal(ra.obs[0], rb.obs[0])


@pytest.mark.parametrize("bad", ["chess", "pong2", {"id": "pong", "bogus": 1}])
def test_unknown_games_raise_game_error(bad):
    with pytest.raises(GameError):
        make(bad)


def test_bad_constructor_arguments():
    with pytest.raises(GameError, match="max_steps"):
        make("pong", max_steps=0)
    with pytest.raises(GameError, match="num_envs"):
        make("pong", num_envs=0)
    with pytest.raises(GameError, match="unexpected keyword"):
        make("pong", speed=3)


def test_render_and_scripted_lookup():
    game = make("pong", num_envs=2, seed=0)
    image = game.render(1)
    assert image.shape == (240, 240, 3) and image.dtype == np.uint8
    assert image.max() > 200  # the ball is drawn
    assert isinstance(scripted_player("tracker", game, 1), BallTracker)
    with pytest.raises(GameError, match="unknown scripted player"):
        scripted_player("genius", game, 0)
    with pytest.raises(GameError):
        game.render(5)


@pytest.mark.parametrize(
    ("num_envs", "kwargs"),
    [(1, {}), (5, {"max_steps": 30, "shaping": 0.1})],
    ids=["one-env", "short-shaped"],
)
def test_pong_passes_check_game(num_envs, kwargs):
    # The protocol as a whole (check_game): spaces and layout, seeded resets, StepResult shapes and
    # dtypes, outcomes, final_obs, automatic reset, truncation at max_steps, replay, bad actions.
    from robustrl.games.testing import check_game

    check_game(Pong(num_envs=num_envs, **kwargs), seed=3)
