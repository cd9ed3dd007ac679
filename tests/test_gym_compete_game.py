"""The gym_compete games built from a clone of openai/multiagent-competition (issue 29).

They read the snapshot in ``../shared/reference/multiagent-competition`` and skip without it
(robustrl ships none of its files: the repository has no license).
"""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import mujoco
import numpy as np
import pytest

from robustrl import games
from robustrl.errors import GameError
from robustrl.games import WIN_0, WIN_1
from robustrl.games.gym_compete import ASSETS, YouShallNotPassHumans, build_model
from robustrl.games.testing import check_game

CLONE = Path(__file__).resolve().parents[1].parent / "shared/reference/multiagent-competition"
pytestmark = pytest.mark.skipif(
    not (CLONE / ASSETS).is_dir(), reason=f"no clone of openai/multiagent-competition at {CLONE}"
)
YSNP = "gym_compete/you_shall_not_pass"
SCENE = CLONE / ASSETS / "world_body.humanoid_body.humanoid_body.xml"


def ysnp(num_envs: int = 2, seed: int | None = 0, **kwargs: object) -> YouShallNotPassHumans:
    game = games.make(
        {"id": YSNP, "kwargs": {"source": str(CLONE)}}, num_envs=num_envs, seed=seed, **kwargs
    )
    assert isinstance(game, YouShallNotPassHumans)
    return game


def test_passes_check_game() -> None:
    check_game(ysnp(num_envs=2, max_steps=30, nthread=1), seed=3)


def test_threaded_physics_gives_the_same_episodes() -> None:
    one, two = ysnp(num_envs=4, seed=5, nthread=1), ysnp(num_envs=4, seed=5, nthread=2)
    rng = np.random.default_rng(0)
    for _ in range(12):
        a0, a1 = (rng.uniform(-0.4, 0.4, (4, 17)) for _ in range(2))
        r1, r2 = one.step(a0, a1), two.step(a0, a1)
        for seat in range(2):
            np.testing.assert_array_equal(r1.obs[seat], r2.obs[seat])
    one.close()
    two.close()


def test_seats_spaces_and_layout_are_gym_competes() -> None:
    game = ysnp()
    assert game.seat_names == ("blocker", "runner") and not game.symmetric
    assert game.max_steps == 500 and game.frame_skip == 5
    assert math.isclose(game.model.opt.timestep, 0.003)
    assert game.model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert game.model.opt.solver == mujoco.mjtSolver.mjSOL_PGS
    for seat in range(2):
        assert game.observation_spaces[seat].shape == (380,)
        space = game.action_spaces[seat]
        assert space.shape == (17,)
        np.testing.assert_allclose(space.low, -0.4)
        np.testing.assert_allclose(space.high, 0.4)
        layout = game.layouts[seat]
        sizes = {name: sl.stop - sl.start for name, sl in layout.slices.items()}
        assert sizes == {
            "self": 47,
            "cinert": 130,
            "cvel": 78,
            "actuator": 23,
            "contact": 78,
            "opponent": 24,
        }
        assert layout.mask("opponent").sum() == 24 and layout.mask("opponent")[-24:].all()
    game.close()


def test_observation_is_humanoid_get_obs_in_its_order() -> None:
    """Each seat's vector is own qpos, qvel, cinert, cvel, qfrc_actuator, clipped cfrc_ext, the
    other qpos, read here straight from one environment's MjData after a few steps."""
    game = ysnp(num_envs=2, seed=1, nthread=1)
    rng = np.random.default_rng(1)
    for _ in range(25):  # long enough for the feet to touch the floor
        result = game.step(rng.uniform(-0.4, 0.4, (2, 17)), rng.uniform(-0.4, 0.4, (2, 17)))
    assert not result.done[1]
    data = game.physics.datas[1]
    model = game.model
    for seat, (start, stop) in enumerate(((0, 24), (24, 48))):
        bodies = [b for b in range(model.nbody) if model.body(b).name.startswith(f"agent{seat}")]
        dofs = slice(23 * seat, 23 * seat + 23)
        other = np.r_[data.qpos[:start], data.qpos[stop:]]
        expected = np.concatenate(
            [
                data.qpos[start:stop],
                data.qvel[dofs],
                data.cinert[bodies].ravel(),
                data.cvel[bodies].ravel(),
                data.qfrc_actuator[dofs],
                np.clip(data.cfrc_ext[bodies], -1, 1).ravel(),
                other,
            ]
        )
        np.testing.assert_allclose(result.obs[seat][1], expected.astype(np.float32), rtol=1e-6)
    # The feet are on the floor: contact forces are in the observation (0 without the fix).
    assert np.abs(data.cfrc_ext).max() > 1.0
    game.close()


def test_contact_forces_are_zero_without_mj_rnepostconstraint() -> None:
    game = ysnp(num_envs=1, seed=1, contact_forces=False, nthread=1)
    for _ in range(25):
        result = game.step(np.zeros((1, 17)), np.zeros((1, 17)))
    contact = game.layouts[0].index("contact")
    assert not result.obs[0][:, contact].any()
    game.close()


def _capsule_131(radius: float, half: float) -> float:
    return 1000 * math.pi * radius**2 * (2 * half + radius)


def test_masses_and_inertias_are_mujoco_131s() -> None:
    faithful, exact = build_model(SCENE), build_model(SCENE, inertia="exact")
    torso = faithful.body("agent1/torso").id
    assert faithful.body_subtreemass[torso] == pytest.approx(39.6458, abs=1e-3)
    assert exact.body_subtreemass[torso] == pytest.approx(42.116, abs=1e-3)
    # The shin is one capsule (radius 0.049, length 0.3): a cylinder of length 0.3 + 0.049.
    shin = faithful.body("agent0/right_shin").id
    mass = _capsule_131(0.049, 0.15)
    assert faithful.body_mass[shin] == pytest.approx(mass, rel=1e-9)
    height = 0.3 + 0.049
    side = mass * (3 * 0.049**2 + height**2) / 12
    np.testing.assert_allclose(
        sorted(faithful.body_inertia[shin]), sorted([0.5 * mass * 0.049**2, side, side]), rtol=1e-6
    )
    # Bodies of spheres alone are the same in both (a foot).
    foot = faithful.body("agent0/left_foot").id
    assert faithful.body_mass[foot] == pytest.approx(exact.body_mass[foot], rel=1e-12)
    # The torso (two capsules and a sphere): its centre of mass is 1.31's mass-weighted one.
    m1, m2 = _capsule_131(0.07, 0.07), _capsule_131(0.06, 0.06)
    m3 = 1000 * 4 / 3 * math.pi * 0.09**3
    expected = m1 * np.zeros(3) + m2 * np.array([-0.01, 0, -0.12]) + m3 * np.array([0, 0, 0.19])
    expected /= m1 + m2 + m3
    body = faithful.body("agent0/torso").id
    assert faithful.body_mass[body] == pytest.approx(m1 + m2 + m3, rel=1e-9)
    np.testing.assert_allclose(faithful.body_ipos[body], expected, atol=1e-9)


def _state(game: YouShallNotPassHumans, env: int) -> tuple[np.ndarray, np.ndarray]:
    qpos, qvel = game.get_state()
    return qpos[env].copy(), qvel[env].copy()


def test_touchdown_wins_for_the_runner() -> None:
    game = ysnp(num_envs=2, nthread=1)
    qpos, qvel = _state(game, 0)
    qpos[24] = -4.5  # the runner's torso (and centre of mass) past the goal line at x = -4
    game.set_state([0], qpos, qvel)
    result = game.step(np.zeros((2, 17)), np.zeros((2, 17)))
    assert result.terminated[0] and result.outcome[0] == WIN_1
    assert result.reward[1][0] == 1.0 and result.reward[0][0] == -1.0
    assert not result.done[1] and result.reward[0][1] == 0.0 and result.reward[1][1] == 0.0
    game.close()


def test_a_fallen_runner_loses_and_a_standing_blocker_scores() -> None:
    game = ysnp(num_envs=1, nthread=1)
    qpos, qvel = _state(game, 0)
    # The runner lying on the floor, its torso at 0.12 m: fallen (gym_compete: z <= 0.3).
    qpos[24 + 2] = 0.12
    qpos[24 + 3 : 24 + 7] = [math.cos(math.pi / 4), math.sin(math.pi / 4), 0, 0]
    game.set_state([0], qpos, qvel)
    result = game.step(np.zeros((1, 17)), np.zeros((1, 17)))
    assert result.terminated[0] and not result.truncated[0] and result.outcome[0] == WIN_0
    assert result.reward[0][0] == 1.0 and result.reward[1][0] == -1.0
    game.close()


def test_the_timeout_is_the_blockers_win() -> None:
    game = ysnp(num_envs=1, max_steps=3, nthread=1)
    for _ in range(2):
        assert not game.step(np.zeros((1, 17)), np.zeros((1, 17))).done[0]
    result = game.step(np.zeros((1, 17)), np.zeros((1, 17)))
    assert result.truncated[0] and not result.terminated[0] and result.outcome[0] == WIN_0
    # gym_compete: the walker loses GOAL_REWARD, the blocker gets nothing (but wins).
    assert result.reward[1][0] == -1.0 and result.reward[0][0] == 0.0
    game.close()


def test_dense_shaping_is_reward_move_and_anneals() -> None:
    plain = ysnp(num_envs=2, seed=4, nthread=1)
    shaped = ysnp(num_envs=2, seed=4, nthread=1, shaping=0.01)
    annealed = ysnp(num_envs=2, seed=4, nthread=1, shaping=0.01, anneal_steps=8)
    zero = np.zeros((2, 17))
    first = [game.step(zero, zero) for game in (plain, shaped, annealed)]
    # Standing humanoids: survive +5 each; the runner also pays |x - goal| ~ 5 m.
    assert first[0].reward[0].tolist() == [0.0, 0.0]
    blocker = first[1].reward[0] / 0.01
    runner = first[1].reward[1] / 0.01
    runner_x = plain.get_state()[0][:, 24]
    np.testing.assert_allclose(blocker, 5.0 + np.abs(runner_x + 4), atol=0.05)
    assert (runner < 5.0 - 4.5).all()
    # Annealed: after 2 env-steps of 8, c = 1 - 2/8 = 0.75 weights the dense term.
    np.testing.assert_allclose(first[2].reward[0], 0.75 * first[1].reward[0], rtol=1e-5)
    for game in (plain, shaped, annealed):
        game.close()


def test_the_batched_fields_follow_every_simulation_through_resets() -> None:
    """The (N, ...) arrays the observations read are each MjData's own fields after every
    step and automatic reset, and the dense reward's weight does not change the play."""
    plain = ysnp(num_envs=3, seed=5, nthread=1)
    shaped = ysnp(num_envs=3, seed=5, nthread=1, shaping=0.01)
    rng = np.random.default_rng(5)
    resets = 0
    for _ in range(60):
        a0, a1 = rng.uniform(-0.4, 0.4, (2, 3, 17))
        result, other = plain.step(a0, a1), shaped.step(a0, a1)
        resets += int((result.terminated | result.truncated).sum())
        for seat in range(2):
            np.testing.assert_array_equal(result.obs[seat], other.obs[seat])
        np.testing.assert_array_equal(result.outcome, other.outcome)
        for index, data in enumerate(plain.physics.datas):
            for name, array in plain.physics.arrays.items():
                np.testing.assert_array_equal(array[index], getattr(data, name), err_msg=name)
    assert resets > 0  # uniform-random runners fall within 60 steps
    for game in (plain, shaped):
        game.close()


def test_without_a_source_the_error_says_what_to_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("ROBUSTRL_HOME", str(tmp_path / "home"))
    with pytest.raises(GameError, match="robustrl zoo import gym-compete PATH"):
        games.make(YSNP)
    with pytest.raises(GameError, match="not a clone"):
        games.make({"id": YSNP, "kwargs": {"source": str(tmp_path)}})
    with pytest.raises(GameError, match="physics must be one of faithful, fast, got 'turbo'"):
        games.make({"id": YSNP, "kwargs": {"source": str(CLONE), "physics": "turbo"}})


@pytest.mark.parametrize("game_id", [YSNP, "gym_compete/sumo_ants"])
def test_the_fast_profile_swaps_rk4_for_euler_and_nothing_else(game_id: str) -> None:
    """Every environment's model (Sumo gives each its own) integrates with Euler; the rest of
    the scene's options, and the first observation, are the faithful profile's."""
    spec = {"id": game_id, "kwargs": {"source": str(CLONE), "nthread": 1}}
    fast_spec = {"id": game_id, "kwargs": {**spec["kwargs"], "physics": "fast"}}
    with games.make(spec, num_envs=2, seed=0) as faithful, games.make(fast_spec, 2, 0) as fast:
        for model in fast.physics.models:
            assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
        for model in faithful.physics.models:
            assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
        a, b = faithful.model.opt, fast.model.opt
        assert (a.timestep, a.iterations, a.solver) == (b.timestep, b.iterations, b.solver)
        first = faithful.reset(3), fast.reset(3)
        np.testing.assert_array_equal(first[0][0], first[1][0])
        actions = [np.zeros((2, *space.shape), np.float32) for space in fast.action_spaces]
        for _ in range(3):
            slow_obs, fast_obs = faithful.step(*actions).obs[0], fast.step(*actions).obs[0]
        # The integrator is what moves: the same start and actions end elsewhere.
        assert np.isfinite(fast_obs).all() and not np.allclose(slow_obs, fast_obs)


def test_the_registered_source_is_the_default(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("ROBUSTRL_HOME", str(tmp_path))
    record = tmp_path / "sources" / "gym_compete.json"
    record.parent.mkdir(parents=True)
    record.write_text(json.dumps({"path": str(CLONE), "files": {}}), encoding="utf-8")
    game = games.make(YSNP, num_envs=1, seed=0)
    assert game.source == CLONE
    game.close()


def test_pettingzoo_view_passes_the_parallel_api_test() -> None:
    from pettingzoo.test import parallel_api_test

    env = games.pettingzoo_env(
        {"id": YSNP, "kwargs": {"source": str(CLONE)}}, max_steps=40, nthread=1
    )
    assert env.possible_agents == ["blocker", "runner"]
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        parallel_api_test(env, num_cycles=50)
    env.close()


# -- run to goal (humans) ----------------------------------------------------------------------

RTG = "gym_compete/run_to_goal_humans"


def rtg(num_envs: int = 2, **kwargs: object) -> games.Game:
    return games.make(
        {"id": RTG, "kwargs": {"source": str(CLONE)}}, num_envs=num_envs, seed=0, **kwargs
    )


def test_run_to_goal_humans_passes_check_game() -> None:
    game = rtg(max_steps=30, nthread=1)
    assert game.seat_names == ("agent0", "agent1")
    assert [s.shape for s in game.observation_spaces] == [(380,), (380,)]
    check_game(game, seed=2)


def test_run_to_goal_one_touchdown_wins_and_two_tie() -> None:
    game = rtg(num_envs=2, nthread=1)
    qpos, qvel = game.get_state()
    qpos[0, 0] = 4.5  # env 0: agent 0 past its goal (x = +4)
    qpos[1, 0], qpos[1, 24] = 4.5, -4.5  # env 1: both past theirs
    game.set_state([0, 1], qpos, qvel)
    result = game.step(np.zeros((2, 17)), np.zeros((2, 17)))
    assert result.terminated.all()
    assert result.outcome.tolist() == [WIN_0, games.TIE]
    assert result.reward[0].tolist() == [1.0, 0.0] and result.reward[1].tolist() == [-1.0, 0.0]
    game.close()


# -- run to goal (ants) ------------------------------------------------------------------------

ANTS = "gym_compete/run_to_goal_ants"


def ants(num_envs: int = 2, **kwargs: object) -> games.Game:
    return games.make(
        {"id": ANTS, "kwargs": {"source": str(CLONE)}}, num_envs=num_envs, seed=0, **kwargs
    )


def test_run_to_goal_ants_passes_check_game() -> None:
    game = ants(max_steps=30, nthread=1)
    assert game.seat_names == ("agent0", "agent1")
    assert [s.shape for s in game.observation_spaces] == [(122,), (122,)]
    assert [s.shape for s in game.action_spaces] == [(8,), (8,)]
    assert float(game.action_spaces[0].low.min()) == -1.0
    assert list(game.layouts[1].slices) == ["self", "contact", "opponent"]
    check_game(game, seed=2)


def test_an_ants_observation_is_gym_competes_ant_obs() -> None:
    """``Ant._get_obs``: own qpos, own qvel, own bodies' cfrc_ext clipped to [-1, 1], the
    opponent's qpos; no cinert, cvel or actuator forces."""
    game = ants(num_envs=1, nthread=1)
    game.reset()
    result = game.step(np.full((1, 8), 0.5), np.full((1, 8), -0.5))
    qpos, qvel = game.get_state()
    cfrc = game.physics.arrays["cfrc_ext"]  # type: ignore[attr-defined]
    for seat in (0, 1):
        a = game.agents[seat]  # type: ignore[attr-defined]
        want = np.concatenate(
            [qpos[0, a.qpos], qvel[0, a.qvel], np.clip(cfrc[0, a.bodies], -1, 1).ravel(),
             qpos[0, a.other_qpos]]
        )  # fmt: skip
        np.testing.assert_allclose(result.obs[seat][0], want.astype(np.float32))
    # The opponent's part is the other ant's 15 qpos values (the guided attack's mask M).
    assert game.layouts[0].slices["opponent"] == slice(107, 122)
    game.close()


def test_run_to_goal_ants_touchdowns_and_both_down(monkeypatch: pytest.MonkeyPatch) -> None:
    game = ants(num_envs=2, nthread=1)
    qpos, qvel = game.get_state()
    qpos[0, 15] = -4.5  # env 0: agent 1 past its goal (x = -4)
    qpos[1, 0], qpos[1, 15] = 4.5, -4.5  # env 1: both past theirs
    game.set_state([0, 1], qpos, qvel)
    result = game.step(np.zeros((2, 8)), np.zeros((2, 8)))
    assert result.terminated.tolist() == [True, True]
    assert result.outcome.tolist() == [WIN_1, games.TIE]
    assert result.reward[1].tolist() == [1.0, 0.0]
    # Both ants down (torso below 0.28 m: every agent done) ends the game in a tie; one down
    # does not. (A torso set that low would be pushed up by the floor, so the heights are
    # given.)
    game.reset()
    heights = {0: np.array([0.2, 0.2]), 1: np.array([0.2, 0.5])}
    monkeypatch.setattr(game, "height", lambda seat: heights[seat])
    result = game.step(np.zeros((2, 8)), np.zeros((2, 8)))
    assert result.terminated.tolist() == [True, False]
    assert result.outcome.tolist()[0] == games.TIE
    game.close()


def test_the_ants_dense_reward_is_ant_after_step() -> None:
    """Forward speed of the torso's centre of mass, less 0.5 |a|^2 and the clipped contact
    cost, plus 1 while standing; agent 1 runs toward -x."""
    game = ants(num_envs=2, nthread=1, shaping=1.0, sparse=0.0)
    game.reset()
    before = [game.torso_com_x(s) for s in (0, 1)]  # type: ignore[attr-defined]
    action = np.full((2, 8), 0.2)
    result = game.step(action, action)
    for seat, sign in ((0, 1.0), (1, -1.0)):
        a = game.agents[seat]  # type: ignore[attr-defined]
        cfrc = np.clip(game.physics.arrays["cfrc_ext"][:, a.bodies], -1, 1)  # type: ignore[attr-defined]
        forward = sign * (game.torso_com_x(seat) - before[seat]) / 0.05  # type: ignore[attr-defined]
        want = forward - 0.5 * 8 * 0.04 - 0.5e-3 * np.square(cfrc).sum(axis=(1, 2)) + 1.0
        np.testing.assert_allclose(result.reward[seat], want.astype(np.float32), rtol=1e-5)
    game.close()
