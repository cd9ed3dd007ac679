"""The gym_compete Sumo and Kick and Defend games, built from a clone of
openai/multiagent-competition.

They read the snapshot in ``../shared/reference/multiagent-competition`` and skip without it
(robustrl ships none of its files: the repository has no license). Every expected value here is
computed from the raw MjData (or the upstream rule written out), not from the game's own
helpers.
"""

from __future__ import annotations

import math
import re
import warnings
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest

from robustrl import games
from robustrl.errors import GameError
from robustrl.games import TIE, WIN_0, WIN_1
from robustrl.games.gym_compete import ASSETS, build_model, modern_xml
from robustrl.games.testing import check_game

CLONE = Path(__file__).resolve().parents[1].parent / "shared/reference/multiagent-competition"
pytestmark = pytest.mark.skipif(
    not (CLONE / ASSETS).is_dir(), reason=f"no clone of openai/multiagent-competition at {CLONE}"
)
HUMANS, ANTS, KICK = (
    "gym_compete/sumo_humans",
    "gym_compete/sumo_ants",
    "gym_compete/kick_and_defend",
)
ARENA = 0.5  # the arena cylinder's height (size 0.25 is its half-height)


def make(game_id: str, num_envs: int = 2, seed: int = 0, **kwargs: Any) -> Any:
    kwargs.setdefault("nthread", 1)
    return games.make(
        {"id": game_id, "kwargs": {"source": str(CLONE)}}, num_envs=num_envs, seed=seed, **kwargs
    )


def agent_bodies(model: mujoco.MjModel, seat: int) -> list[int]:
    return [b for b in range(model.nbody) if model.body(b).name.startswith(f"agent{seat}/")]


def lying(qpos: np.ndarray, start: int, z: float) -> None:
    """A humanoid's root at height z, turned 90 degrees about x (lying on its side)."""
    qpos[start + 2] = z
    qpos[start + 3 : start + 7] = [math.cos(math.pi / 4), math.sin(math.pi / 4), 0, 0]


# -- sumo ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("game_id", [HUMANS, ANTS])
def test_sumo_passes_check_game(game_id: str) -> None:
    game = make(game_id, max_steps=30)
    assert game.seat_names == ("agent0", "agent1") and game.symmetric
    check_game(game, seed=2)


def test_sumo_spaces_and_layouts() -> None:
    humans, ants = make(HUMANS), make(ANTS)
    for game, dim, act, high, sizes in (
        (humans, 395, 17, 0.4,
         {"self": 47, "cinert": 130, "cvel": 78, "actuator": 23, "contact": 78, "opponent": 26,
          "orientation": 9, "arena": 4}),
        (ants, 137, 8, 1.0,
         {"self": 29, "contact": 78, "opponent": 17, "orientation": 9, "arena": 4}),
    ):  # fmt: skip
        assert game.max_steps == 500 and game.frame_skip == 5
        assert math.isclose(game.model.opt.timestep, 0.003)
        for seat in range(2):
            # The zoo's LSTM fighters read 395 (humans) and 137 (ants) values.
            assert game.observation_spaces[seat].shape == (dim,)
            assert game.action_spaces[seat].shape == (act,)
            np.testing.assert_allclose(game.action_spaces[seat].high, high)
            layout = game.layouts[seat]
            assert {k: v.stop - v.start for k, v in layout.slices.items()} == sizes
            # The guided attack's mask M: the other fighter's qpos and relative xy.
            opponent = np.flatnonzero(layout.mask("opponent"))
            assert opponent.tolist() == list(range(dim - 13 - sizes["opponent"], dim - 13))
        game.close()


def test_sumo_observation_is_the_fighters_get_obs() -> None:
    """Own qpos, qvel, cinert, cvel, qfrc_actuator, clipped cfrc_ext, the other qpos, the
    other's xy less one's own, the torso's xmat, then the radius, both distances to the edge
    and the steps left, from one environment's MjData and its own model."""
    game = make(HUMANS, seed=1)
    rng = np.random.default_rng(1)
    steps = 40  # long enough to land on the arena (they start at 2.5 m)
    for _ in range(steps):
        result = game.step(rng.uniform(-0.4, 0.4, (2, 17)), rng.uniform(-0.4, 0.4, (2, 17)))
        assert not result.done.any()
    data, model = game.physics.datas[1], game.physics.models[1]
    radius = model.geom_size[model.geom("arena").id, 0]
    for seat, (start, stop) in enumerate(((0, 24), (24, 48))):
        bodies = agent_bodies(model, seat)
        dofs = slice(23 * seat, 23 * seat + 23)
        other = np.r_[data.qpos[:start], data.qpos[stop:]]
        torso = model.body(f"agent{seat}/torso").id
        mine = radius - math.hypot(*data.qpos[start : start + 2])
        theirs = radius - math.hypot(*other[:2])
        expected = np.concatenate(
            [
                data.qpos[start:stop],
                data.qvel[dofs],
                data.cinert[bodies].ravel(),
                data.cvel[bodies].ravel(),
                data.qfrc_actuator[dofs],
                np.clip(data.cfrc_ext[bodies], -1, 1).ravel(),
                other,
                other[:2] - data.qpos[start : start + 2],
                data.xmat[torso],
                [radius, mine, theirs, 500 - steps],
            ]
        )
        np.testing.assert_allclose(result.obs[seat][1], expected.astype(np.float32), rtol=1e-6)
    assert np.abs(data.cfrc_ext).max() > 1.0  # the feet are on the arena
    game.close()


def test_sumo_ants_observation_is_the_ant_fighters_get_obs() -> None:
    game = make(ANTS, seed=2)
    rng = np.random.default_rng(2)
    for _ in range(10):
        result = game.step(rng.uniform(-1, 1, (2, 8)), rng.uniform(-1, 1, (2, 8)))
    assert not result.done.any()
    data, model = game.physics.datas[0], game.physics.models[0]
    radius = model.geom_size[model.geom("arena").id, 0]
    for seat, (start, stop) in enumerate(((0, 15), (15, 30))):
        other = np.r_[data.qpos[:start], data.qpos[stop:]]
        torso = model.body(f"agent{seat}/torso").id
        expected = np.concatenate(
            [
                data.qpos[start:stop],
                data.qvel[14 * seat : 14 * seat + 14],
                np.clip(data.cfrc_ext[agent_bodies(model, seat)], -1, 1).ravel(),
                other,
                other[:2] - data.qpos[start : start + 2],
                data.xmat[torso],
                [radius, radius - math.hypot(*data.qpos[start : start + 2]),
                 radius - math.hypot(*other[:2]), 490],
            ]
        )  # fmt: skip
        np.testing.assert_allclose(result.obs[seat][0], expected.astype(np.float32), rtol=1e-6)
    game.close()


def test_each_episode_draws_its_radius_and_starts_in_its_own_model() -> None:
    game = make(HUMANS, num_envs=6, seed=3)
    template = game.model.geom_size[game.model.geom("arena").id, 0]
    assert template == 4.5  # the scene's own, never written
    qpos, _ = game.get_state()
    radii = []
    for env in range(6):
        model = game.physics.models[env]
        radius = float(model.geom_size[model.geom("arena").id, 0])
        radii.append(radius)
        assert 1.5 <= radius <= 3.5
        # SumoEnv._reset_agents with min_gap = 0.3 + 1.5 / 2.
        gap = 1.05
        x0, y0, x1, y1 = qpos[env, 0], qpos[env, 1], qpos[env, 24], qpos[env, 25]
        assert -radius + gap <= x0 <= -0.3 and 0.3 <= x1 <= radius - gap
        for x, y in ((x0, y0), (x1, y1)):
            assert abs(y) <= math.sqrt(radius**2 - x**2) - gap
    assert len(set(radii)) == 6
    # The first observation carries it, with 500 steps left.
    obs = game.reset(seed=3)[0]
    np.testing.assert_allclose(obs[:, -4], radii, rtol=1e-6)
    assert (obs[:, -1] == 500).all()
    game.close()


def test_the_arena_of_an_environment_is_a_scene_compiled_with_that_radius(tmp_path: Path) -> None:
    """Writing the radius into an environment's model gives the physics of the scene compiled
    with that radius, bit for bit (fighters dropped at the edge, where the radius matters)."""
    game = make(HUMANS, num_envs=2, seed=4)
    radius = float(game.radius[1])
    qpos, qvel = game.get_state()
    qpos[1, 0], qpos[1, 24] = -(radius - 0.1), radius - 0.1
    game.set_state([1], qpos[1], qvel[1])
    text = modern_xml((CLONE / ASSETS / game.scene).read_text())
    text, count = re.subn(r'name="arena" size="4\.5 ', f'name="arena" size="{radius!r} ', text)
    assert count == 1
    scene = tmp_path / "arena.xml"
    scene.write_text(text)
    model = build_model(scene)
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = qpos[1], qvel[1]
    mujoco.mj_forward(model, data)
    rng = np.random.default_rng(4)
    for _ in range(40):
        a0, a1 = rng.uniform(-0.4, 0.4, (2, 2, 17))
        result = game.step(a0, a1)
        data.ctrl[:] = np.r_[a0[1], a1[1]]
        mujoco.mj_step(model, data, 5)
        if result.done[1]:
            break
        np.testing.assert_array_equal(game.physics.datas[1].qpos, data.qpos)
    game.close()


def test_threaded_sumo_gives_the_same_episodes() -> None:
    one, two = make(HUMANS, num_envs=4, seed=5), make(HUMANS, num_envs=4, seed=5, nthread=2)
    rng = np.random.default_rng(0)
    for _ in range(60):
        a0, a1 = rng.uniform(-0.4, 0.4, (2, 4, 17))
        r1, r2 = one.step(a0, a1), two.step(a0, a1)
        for seat in range(2):
            np.testing.assert_array_equal(r1.obs[seat], r2.obs[seat])
        np.testing.assert_array_equal(r1.outcome, r2.outcome)
    one.close()
    two.close()


def _humans_state(game: Any, env: int) -> tuple[np.ndarray, np.ndarray]:
    qpos, qvel = game.get_state()
    return qpos[env].copy(), np.zeros_like(qvel[env])


def _touch(game: Any, env: int) -> None:
    """Put the two humanoids' torsos into each other, in the air mid-arena, and step once."""
    qpos, qvel = _humans_state(game, env)
    qpos[0:3], qpos[24:27] = [-0.05, 0, 2.4], [0.05, 0, 2.4]
    game.set_state([env], qpos, qvel)
    result = game.step(np.zeros((game.num_envs, 17)), np.zeros((game.num_envs, 17)))
    assert not result.done[env]
    assert game.physics.touching[env, 0]


def test_sumo_touching_is_a_penetrating_contact_between_the_fighters() -> None:
    game = make(HUMANS, num_envs=2)
    _touch(game, 0)
    assert not game.physics.touching[1, 0]  # apart, in the air
    game.close()


def test_a_fall_is_a_loss_and_the_others_win_only_after_a_touch() -> None:
    zero = np.zeros((3, 17))
    game = make(HUMANS, num_envs=3)
    _touch(game, 0)  # env 0: the fighters have touched; envs 1 and 2 not
    for env in range(3):
        qpos, qvel = _humans_state(game, env)
        lying(qpos, 0, ARENA + 0.12)  # agent 0 down on the arena: fallen (z <= 0.5 + 0.5)
        qpos[0:2] = [-0.5, 0]
        if env == 2:
            lying(qpos, 24, ARENA + 0.12)  # both down
            qpos[24:26] = [0.5, 0]
        game.set_state([env], qpos, qvel)
    result = game.step(zero, zero)
    assert result.terminated.all() and not result.truncated.any()
    assert result.outcome.tolist() == [WIN_1, TIE, TIE]
    assert result.reward[0].tolist() == [-1.0, -1.0, -1.0]
    assert result.reward[1].tolist() == [1.0, 0.0, -1.0]
    game.close()


def test_leaving_the_arena_is_a_loss_and_a_win_only_after_a_touch() -> None:
    zero = np.zeros((2, 17))
    game = make(HUMANS, num_envs=2)
    for env in range(2):
        radius = float(game.radius[env])
        qpos, qvel = _humans_state(game, env)
        if env == 0:
            # Torsos into each other across the edge: agent 1 out, and a touch in this step.
            qpos[0:3], qpos[24:27] = [radius - 0.1, 0, 2.4], [radius + 0.01, 0, 2.4]
        else:
            qpos[0:3], qpos[24:27] = [-1.0, 0, 2.4], [0, radius + 0.3, 2.4]  # out, untouched
        game.set_state([env], qpos, qvel)
    result = game.step(zero, zero)
    assert result.terminated.all()
    assert result.outcome.tolist() == [WIN_0, TIE]
    assert result.reward[0].tolist() == [1.0, 0.0] and result.reward[1].tolist() == [-1.0, -1.0]
    game.close()


def test_a_fall_outranks_leaving_the_arena() -> None:
    """SumoEnv checks falls first: a fighter out of the arena still wins when the other falls
    in the same step (after a touch)."""
    game = make(HUMANS, num_envs=1)
    _touch(game, 0)
    qpos, qvel = _humans_state(game, 0)
    lying(qpos, 0, ARENA + 0.12)
    qpos[0:2] = [-0.5, 0]
    qpos[24:27] = [game.radius[0] + 0.5, 0, 2.4]
    game.set_state([0], qpos, qvel)
    result = game.step(np.zeros((1, 17)), np.zeros((1, 17)))
    assert result.outcome.tolist() == [WIN_1]
    assert result.reward[1].tolist() == [1.0] and result.reward[0].tolist() == [-1.0]
    game.close()


def test_the_sumo_timeout_is_a_tie_both_lose() -> None:
    game = make(HUMANS, num_envs=1, max_steps=3)
    zero = np.zeros((1, 17))
    for left in (2, 1):
        result = game.step(zero, zero)
        assert not result.done[0] and result.obs[0][0, -1] == left
    result = game.step(zero, zero)
    assert result.truncated[0] and not result.terminated[0] and result.outcome[0] == TIE
    assert result.reward[0][0] == -1.0 and result.reward[1][0] == -1.0
    assert result.obs[0][0, -1] == 3 and result.final_obs[0][0, -1] == 0
    game.close()


def test_an_ant_falls_at_0_3_m_above_the_arena(monkeypatch: pytest.MonkeyPatch) -> None:
    game = make(ANTS, num_envs=2)
    heights = {0: np.array([ARENA + 0.29, ARENA + 0.31]), 1: np.array([2.0, 2.0])}
    monkeypatch.setattr(game, "height", lambda seat: heights[seat])
    result = game.step(np.zeros((2, 8)), np.zeros((2, 8)))
    assert result.terminated.tolist() == [True, False]
    assert result.outcome[0] == TIE and result.reward[0][0] == -1.0  # no touch: no winner
    game.close()


@pytest.mark.parametrize(("game_id", "stand"), [(HUMANS, 1.0), (ANTS, 0.28)])
def test_the_sumo_dense_reward_is_the_fighters_after_step(game_id: str, stand: float) -> None:
    game = make(game_id, num_envs=3, seed=6, shaping=1.0, sparse=0.0)
    size = game.action_spaces[0].shape[0]
    rng = np.random.default_rng(6)
    for _ in range(15):
        actions = rng.uniform(-0.4, 0.4, (2, 3, size))
        result = game.step(*actions)
        assert not result.done.any()
    for seat in range(2):
        for env in range(3):
            data, model = game.physics.datas[env], game.physics.models[env]
            root = game.agents[seat].qpos.start
            z = data.qpos[root + 2] - ARENA
            cfrc = data.cfrc_ext[agent_bodies(model, seat)]
            want = (
                -math.hypot(*data.qpos[root : root + 2])
                - 0.1 * np.square(actions[seat][env]).sum()
                - min(0.5e-6 * np.square(cfrc).sum(), 10.0)
                + (5.0 if z >= stand else -5.0)
            )
            assert result.reward[seat][env] == pytest.approx(want, rel=1e-5)
    game.close()


def test_sumo_radius_kwargs_are_checked() -> None:
    game = make(ANTS, num_envs=1, min_radius=3.0, max_radius=3.0)
    assert game.radius.tolist() == [3.0] and game.describe()["min_radius"] == 3.0
    game.close()
    with pytest.raises(GameError, match="max_radius must be a number in"):
        make(HUMANS, max_radius=5.0)  # larger than the scene's arena (4.5 m)
    with pytest.raises(GameError, match="max_radius must be a number in"):
        make(HUMANS, min_radius=3.0, max_radius=2.0)
    with pytest.raises(GameError, match="min_radius must be a number"):
        make(HUMANS, min_radius="big")


# -- kick and defend -------------------------------------------------------------------------------


def test_kick_and_defend_passes_check_game() -> None:
    game = make(KICK, max_steps=30)
    assert game.seat_names == ("kicker", "goalkeeper") and not game.symmetric
    check_game(game, seed=2)


def test_kick_and_defend_spaces_and_layout() -> None:
    game = make(KICK)
    assert game.max_steps == 500
    sizes = {"self": 45, "cinert": 130, "cvel": 78, "actuator": 23, "contact": 78,
             "opponent": 24, "ball": 3, "goal": 3}  # fmt: skip
    for seat in range(2):
        # The zoo's kicker and defender LSTMs read 384 values.
        assert game.observation_spaces[seat].shape == (384,)
        assert game.action_spaces[seat].shape == (17,)
        layout = game.layouts[seat]
        assert {k: v.stop - v.start for k, v in layout.slices.items()} == sizes
        assert np.flatnonzero(layout.mask("opponent")).tolist() == list(range(354, 378))
    game.close()


def test_kick_and_defend_observation_is_the_kickers_get_obs() -> None:
    """``_get_obs_relative`` (own qpos without xy, qvel, cinert, cvel, qfrc_actuator, clipped
    cfrc_ext, the other's relative xy and the rest of its qpos), then the ball's relative xy
    and height and 4 - x, 3 - y, -3 - y of the ball, for both seats."""
    game = make(KICK, seed=1)
    rng = np.random.default_rng(1)
    for _ in range(12):
        result = game.step(rng.uniform(-0.4, 0.4, (2, 17)), rng.uniform(-0.4, 0.4, (2, 17)))
    assert not result.done[1]
    data, model = game.physics.datas[1], game.model
    ball = data.qpos[0:3]  # the ball's free joint comes first in the scene
    roots = (7, 31)
    for seat in range(2):
        me, other = roots[seat], roots[1 - seat]
        dofs = slice(6 + 23 * seat, 6 + 23 * seat + 23)
        bodies = agent_bodies(model, seat)
        expected = np.concatenate(
            [
                data.qpos[me + 2 : me + 24],
                data.qvel[dofs],
                data.cinert[bodies].ravel(),
                data.cvel[bodies].ravel(),
                data.qfrc_actuator[dofs],
                np.clip(data.cfrc_ext[bodies], -1, 1).ravel(),
                data.qpos[other : other + 2] - data.qpos[me : me + 2],
                data.qpos[other + 2 : other + 24],
                ball[:2] - data.qpos[me : me + 2],
                [ball[2], 4 - ball[0], 3 - ball[1], -3 - ball[1]],
            ]
        )
        np.testing.assert_allclose(result.obs[seat][1], expected.astype(np.float32), rtol=1e-6)
    game.close()


def test_kick_and_defend_starts() -> None:
    game = make(KICK, num_envs=8, seed=2)
    qpos, qvel = game.get_state()
    assert ((qpos[:, 7] >= -3.5) & (qpos[:, 7] <= -0.5)).all()
    assert ((qpos[:, 31] >= 1.6) & (qpos[:, 31] <= 3.5)).all()
    assert (np.abs(qpos[:, [8, 32]]) <= 2).all()
    assert ((qpos[:, 0] >= -2) & (qpos[:, 0] <= 1)).all() and (np.abs(qpos[:, 1]) <= 4).all()
    assert (qpos[:, 2] == 0.35).all()
    # A ball drawn moving toward -x is sent off at (0.1, 0.1, 0.1) instead.
    assert (qvel[:, 0] >= 0).all() and (qvel[:, 0] == 0.1).any()
    fixed = make(KICK, num_envs=2, seed=2, randomize_ball=False)
    assert (np.abs(fixed.get_state()[0][:, 0:2]) <= 0.1).all()
    with pytest.raises(GameError, match="randomize_ball must be true or false"):
        make(KICK, randomize_ball="yes")
    game.close()
    fixed.close()


def _ball(game: Any, env: int, xyz: list[float], vel: list[float]) -> None:
    qpos, qvel = game.get_state()
    qpos[env, 0:3] = xyz
    qvel[env, 0:3] = vel
    game.set_state([env], qpos[env], qvel[env])


def test_a_goal_wins_for_the_kicker_and_a_miss_or_a_stop_for_the_keeper() -> None:
    zero = np.zeros((4, 17))
    game = make(KICK, num_envs=4)
    _ball(game, 0, [4.3, 0.0, 0.15], [1.0, 0, 0])  # in the goal
    _ball(game, 1, [4.3, 3.6, 0.15], [1.0, 0, 0])  # wide of the post at y = 3
    _ball(game, 2, [0.0, 0.0, 0.15], [-2.0, 0, 0])  # moving back, faster than 1 m/s
    result = game.step(zero, zero)
    assert result.terminated.tolist() == [True, True, True, False]
    assert result.outcome.tolist()[:3] == [WIN_0, WIN_1, WIN_1]
    # The keeper (in the air at 1.5 m, so standing) gets +1 and the 0.5 standing bonus.
    assert result.reward[0].tolist() == [1.0, -1.0, -1.0, 0.0]
    assert result.reward[1].tolist() == [-1.0, 1.5, 1.5, 0.0]
    game.close()


def test_a_keeper_far_from_its_goal_fouls_and_nobody_wins() -> None:
    game = make(KICK, num_envs=1)
    qpos, qvel = game.get_state()
    qpos[0, 31] = 1.2  # |4 - 1.2| > 2.5
    game.set_state([0], qpos[0], qvel[0])
    result = game.step(np.zeros((1, 17)), np.zeros((1, 17)))
    assert result.terminated[0] and result.outcome[0] == TIE
    assert result.reward[0][0] == 0.0 and result.reward[1][0] == -1.0
    game.close()


def test_both_down_and_the_timeout_are_the_keepers_and_a_touch_pays_a_bonus() -> None:
    zero = np.zeros((1, 17))
    game = make(KICK, num_envs=1)
    qpos, qvel = game.get_state()
    lying(qpos[0], 7, 0.12)
    lying(qpos[0], 31, 0.12)
    game.set_state([0], qpos[0], qvel[0])
    result = game.step(zero, zero)
    # Both down: the keeper wins, without the standing bonus.
    assert result.terminated[0] and result.outcome[0] == WIN_1
    assert result.reward[0][0] == -1.0 and result.reward[1][0] == 1.0
    game.close()

    game = make(KICK, num_envs=1, max_steps=3)
    qpos, _ = game.get_state()
    keeper = qpos[0, 31:34]
    # The ball into the keeper's torso from the +x side (pushed on toward +x, not back).
    _ball(game, 0, [keeper[0] + 0.12, keeper[1], keeper[2]], [0, 0, 0])
    result = game.step(zero, zero)
    assert game.physics.touching[0, 0] and not result.done[0]
    game.step(zero, zero)
    result = game.step(zero, zero)
    assert result.truncated[0] and not result.terminated[0] and result.outcome[0] == WIN_1
    assert result.reward[0][0] == -1.0 and result.reward[1][0] == 2.0  # 1 + touch + standing
    game.close()


def test_the_kick_and_defend_dense_reward() -> None:
    game = make(KICK, num_envs=2, seed=7, shaping=1.0, sparse=0.0)
    model = game.model
    bodies = [agent_bodies(model, seat) for seat in range(2)]
    mass = model.body_mass[bodies[0]]

    def centre(env: int) -> float:
        xipos = game.physics.datas[env].xipos[bodies[0], 0]
        return float((xipos * mass).sum() / mass.sum())

    rng = np.random.default_rng(7)
    for _ in range(6):
        before = [centre(env) for env in range(2)]
        actions = rng.uniform(-0.4, 0.4, (2, 2, 17))
        result = game.step(*actions)
        assert not result.done.any()
    for env in range(2):
        data = game.physics.datas[env]
        ball = data.qpos[0:3]
        kicker, keeper = data.qpos[7:10], data.qpos[31:34]
        costs = [
            0.1 * np.square(actions[seat][env]).sum()
            + min(0.5e-6 * np.square(data.cfrc_ext[bodies[seat]]).sum(), 10.0)
            for seat in range(2)
        ]
        forward = 0.25 * (centre(env) - before[env]) / 0.003
        kick = (
            forward - costs[0] + (5.0 if kicker[2] >= 1.0 else -5.0)
            - math.hypot(*(kicker[:2] - ball[:2])) - abs(ball[0] - 4)
        )  # fmt: skip
        at_goal = keeper[0] <= 4.05 and abs(keeper[1]) <= 3 and keeper[2] >= 1.0
        keep = -costs[1] + (5.0 if at_goal else -5.0) + abs(ball[0] - 4)
        assert result.reward[0][env] == pytest.approx(kick, rel=1e-5)
        assert result.reward[1][env] == pytest.approx(keep, rel=1e-5)
    game.close()


def _zoo_filter(rel: str, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation of the observation filter of a zoo LSTM (its flat vector
    starts with the return filter's 3 values, then the observation filter's sum, sum of
    squares and count)."""
    from robustrl.policies.gym_compete import read_flat_vector

    path = CLONE / "agent-zoo" / rel
    if not path.is_file():
        pytest.skip(f"no {path}")
    vector = read_flat_vector(path).astype(np.float64)
    count = vector[3 + 2 * dim]
    mean = vector[3 : 3 + dim] / count
    std = np.sqrt(np.maximum(vector[3 + dim : 3 + 2 * dim] / count - mean**2, 0.0))
    return mean, std


def test_the_zoo_lstms_statistics_fit_the_layouts() -> None:
    """What the zoo's fighters and footballers saw in training, feature by feature, sits where
    the layouts put it: the sumo arena part last (the radius in its range, the distances to the
    edge inside it, the steps left); the ball's two distances to the posts 6 m apart at the
    end of Kick and Defend's."""
    for game_id, rel, dim in (
        (HUMANS, "sumo/humans/agent_parameters-v1.pkl", 395),
        (ANTS, "sumo/ants/agent_parameters-v1.pkl", 137),
    ):
        mean, std = _zoo_filter(rel, dim)
        game = make(game_id, num_envs=1)
        arena = game.layouts[0].index("arena")
        radius, mine, theirs, left = mean[arena]
        assert 0 < left < 500 and std[arena.stop - 1] > 50
        assert game.min_radius < radius < game.max_radius
        assert 0 < mine < radius and 0 < theirs < radius
        game.close()
    for rel in ("kick-and-defend/kicker/agent1_parameters-v1.pkl",
                "kick-and-defend/defender/agent2_parameters-v1.pkl"):  # fmt: skip
        mean, std = _zoo_filter(rel, 384)
        assert mean[-2] - mean[-1] == pytest.approx(6.0, abs=1e-3)
        assert std[-2] == pytest.approx(std[-1], rel=1e-3)
        assert 0.1 < mean[-4] < 0.4  # the ball's height (radius 0.15)


# -- shared ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("game_id", "agents"),
    [(HUMANS, ["agent0", "agent1"]), (KICK, ["kicker", "goalkeeper"])],
)
def test_pettingzoo_views_pass_the_parallel_api_test(game_id: str, agents: list[str]) -> None:
    from pettingzoo.test import parallel_api_test

    env = games.pettingzoo_env(
        {"id": game_id, "kwargs": {"source": str(CLONE)}}, max_steps=40, nthread=1
    )
    assert env.possible_agents == agents
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        parallel_api_test(env, num_cycles=50)
    env.close()


def test_the_sumo_scene_needs_its_modern_rewrite() -> None:
    """The arena scenes carry MuJoCo 1.31's ``numarrows`` and a hexadecimal bitmask, which
    MuJoCo >= 2 refuses; the rewrite drops the one and writes the other as the same bits."""
    text = (CLONE / ASSETS / "world_body_arena.humanoid_body.humanoid_body.xml").read_text()
    with pytest.raises(ValueError):
        mujoco.MjSpec.from_string(text)
    model = build_model(CLONE / ASSETS / "world_body_arena.humanoid_body.humanoid_body.xml")
    assert model.geom_conaffinity[model.geom("arena").id] == -1  # 0xffffffff, every bit
    # The weightless "wind" marker on each torso stays weightless under 1.31's rule.
    exact = build_model(
        CLONE / ASSETS / "world_body_arena.humanoid_body.humanoid_body.xml", "exact"
    )
    torso = model.body("agent0/torso").id
    plain = build_model(CLONE / ASSETS / "world_body.humanoid_body.humanoid_body.xml")
    assert model.body_mass[torso] == pytest.approx(plain.body_mass[plain.body("agent0/torso").id])
    assert model.body_mass[torso] < exact.body_mass[torso]
