"""The MuJoCo games: spaces, layouts, determinism, resets, outcomes, backends, errors."""

from __future__ import annotations

import numpy as np
import pytest

from robustrl.errors import GameError
from robustrl.games import ONGOING, TIE, WIN_0, WIN_1, make
from robustrl.games.mujoco_bodies import AVAILABLE_BACKENDS
from robustrl.games.mujoco_games import Sumo, YouShallNotPass


def random_actions(game, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A batch of uniform random actions for both seats."""
    return tuple(  # type: ignore[return-value]
        rng.uniform(s.low, s.high, (game.num_envs, *s.shape)).astype(np.float32)
        for s in game.action_spaces
    )


@pytest.fixture
def ysnp():
    game = YouShallNotPass(num_envs=3)
    game.reset(0)
    yield game
    game.close()


@pytest.fixture
def sumo():
    game = Sumo(num_envs=3)
    game.reset(0)
    yield game
    game.close()


def test_ant_spaces_and_layouts(ysnp, sumo):
    for game, task in ((ysnp, 2), (sumo, 3)):
        for seat in range(2):
            space = game.action_spaces[seat]
            assert space.shape == (8,) and space.dtype == np.float32
            assert np.all(space.low == -1) and np.all(space.high == 1)
            layout = game.layouts[seat]
            assert layout.names == ("self", "opponent", "task", "time")
            sizes = {name: sl.stop - sl.start for name, sl in layout.slices.items()}
            # self: 13 qpos (no x, y) + 14 qvel; opponent: 13 bodies x 3 + torso velocity 3.
            assert sizes == {"self": 27, "opponent": 42, "task": task, "time": 1}
            assert game.observation_spaces[seat].shape == (layout.size,)
    obs0, obs1 = ysnp.observe()
    assert obs0.shape == (3, 72) and obs1.shape == (3, 72) and obs0.dtype == np.float32
    assert ysnp.seat_names == ("runner", "blocker") and not ysnp.symmetric
    assert sumo.symmetric and sumo.id == "sumo" and ysnp.id == "you_shall_not_pass"
    assert ysnp.max_steps == 500 and ysnp.frame_skip == 5


def test_one_arena_floor_and_two_bodies(ysnp):
    model = ysnp.model
    planes = [g for g in range(model.ngeom) if model.geom_type[g] == 0]  # mjGEOM_PLANE
    assert [model.geom(g).name for g in planes] == ["floor"]
    assert model.nlight == 1
    names = [model.body(b).name for b in range(model.nbody)]
    assert "p0_torso" in names and "p1_torso" in names
    assert model.nu == 16

    # Collision filters: the bodies collide with each other and the floor, an ant not with itself.
    def collide(g1: int, g2: int) -> bool:
        return bool(
            (model.geom_contype[g1] & model.geom_conaffinity[g2])
            | (model.geom_contype[g2] & model.geom_conaffinity[g1])
        )

    seat_geoms = [
        [g for g in range(model.ngeom) if model.geom_bodyid[g] in ysnp.arena.bodies[seat]]
        for seat in range(2)
    ]
    assert len(seat_geoms[0]) == len(seat_geoms[1]) == 13
    assert all(collide(a, b) for a in seat_geoms[0] for b in seat_geoms[1])
    assert all(collide(planes[0], g) for g in seat_geoms[0] + seat_geoms[1])
    assert not any(collide(a, b) for a in seat_geoms[0] for b in seat_geoms[0])


def test_own_frame_is_mirrored_for_seat_1(sumo):
    # At reset both ants stand facing each other: each sees the other ahead (+x), at ~2 m.
    obs0, obs1 = sumo.observe()
    opp = sumo.layouts[0].index("opponent")
    for obs in (obs0, obs1):
        torso_rel = obs[:, opp][:, 0:3]
        assert np.all(torso_rel[:, 0] > 1.5) and np.all(np.abs(torso_rel[:, 1]) < 0.5)
        # The own root quaternion in the own frame is near identity for both seats.
        assert np.all(np.abs(obs[:, 1]) > 0.95)


@pytest.mark.parametrize("body", ["ant", "humanoid"])
def test_mirrored_states_look_the_same_from_both_seats(body):
    # Put seat 1 in the half-turn image of seat 0's (perturbed) state: both seats must then see
    # exactly the same observation, which is what lets one policy play either seat.
    game = Sumo(num_envs=2, body=body)
    try:
        game.reset(3)
        rng = np.random.default_rng(0)
        for _ in range(12):  # long enough for the humanoids' feet to touch the floor
            game.step(*(0.3 * a for a in random_actions(game, rng)))
        qpos, qvel = game.get_state()
        (a, b), (va, vb) = game.arena.qpos, game.arena.qvel
        q, v = qpos[:, a], qvel[:, va]
        mirror_q, mirror_v = q.copy(), v.copy()
        mirror_q[:, 0:2] *= -1
        w, x, y, z = q[:, 3:7].T  # (0, 0, 0, 1) * (w, x, y, z): a half turn about world z
        mirror_q[:, 3:7] = np.stack([-z, -y, x, w], axis=1)
        mirror_v[:, 0:2] *= -1  # linear velocity is in world axes; angular is body-local
        qpos[:, b], qvel[:, vb] = mirror_q, mirror_v
        game.set_state(np.arange(2), qpos, qvel)
        obs0, obs1 = game.observe()
        layout = game.layouts[0]
        contact = layout.mask("contact") if "contact" in layout else np.zeros(layout.size, bool)
        np.testing.assert_allclose(obs0[:, ~contact], obs1[:, ~contact], rtol=1e-5, atol=1e-5)
        if contact.any():
            # Contact forces come from an iterative solver whose constraint order differs
            # between the two bodies, so they agree to solver precision only.
            assert np.abs(obs0[:, contact]).max() > 0.5  # the feet are on the floor
            np.testing.assert_allclose(obs0[:, contact], obs1[:, contact], atol=1e-2)
    finally:
        game.close()


def test_humanoid_construction_and_steps():
    game = YouShallNotPass(num_envs=2, body="humanoid")
    try:
        obs0, _ = game.reset(1)
        layout = game.layouts[0]
        assert layout.names == ("self", "contact", "opponent", "task", "time")
        assert game.action_spaces[0].shape == (17,)
        assert np.allclose(game.action_spaces[1].high, 0.4)
        assert obs0.shape == (2, layout.size) == (2, 45 + 78 + 42 + 2 + 1)
        rng = np.random.default_rng(0)
        for _ in range(3):
            result = game.step(*random_actions(game, rng))
            assert np.isfinite(result.obs[0]).all() and np.isfinite(result.obs[1]).all()
            contact = result.obs[0][:, layout.index("contact")]
            assert np.abs(contact).max() <= 1.0
    finally:
        game.close()


def test_opponent_slice_tracks_only_the_opponent(sumo):
    qpos, qvel = sumo.get_state()
    base = sumo.observe()
    p0q, p1q = sumo.arena.qpos
    p1v = sumo.arena.qvel[1]
    for layout in sumo.layouts:
        assert layout.mask("opponent").sum() == 42

    # Move only seat 1's body (a joint angle, and its torso velocity): seat 0's opponent slice
    # changes, seat 0's other features do not.
    q, v = qpos.copy(), qvel.copy()
    q[:, p1q.start + 7] += 0.3
    v[:, p1v.start] += 0.5
    sumo.set_state(np.arange(3), q, v)
    moved = sumo.observe()
    mask = sumo.layouts[0].mask("opponent")
    assert np.all(np.abs(moved[0][:, mask] - base[0][:, mask]).max(axis=1) > 1e-3)
    np.testing.assert_array_equal(moved[0][:, ~mask], base[0][:, ~mask])
    # From seat 1's side its own features changed and the opponent slice did not.
    mask1 = sumo.layouts[1].mask("opponent")
    np.testing.assert_array_equal(moved[1][:, mask1], base[1][:, mask1])
    assert np.abs(moved[1][:, ~mask1] - base[1][:, ~mask1]).max() > 1e-3

    # Moving only seat 0's joints leaves seat 0's opponent slice alone.
    q2 = qpos.copy()
    q2[:, p0q.start + 8] -= 0.2
    sumo.set_state(np.arange(3), q2, qvel)
    own = sumo.observe()
    np.testing.assert_array_equal(own[0][:, mask], base[0][:, mask])
    assert np.abs(own[0][:, ~mask] - base[0][:, ~mask]).max() > 1e-3


def run(game, seed: int, steps: int) -> list[np.ndarray]:
    rng = np.random.default_rng(123)
    trace = list(game.reset(seed))
    for _ in range(steps):
        result = game.step(*random_actions(game, rng))
        trace += [*result.obs, result.reward[0], result.outcome]
    return trace


def test_same_seed_same_episodes():
    a, b = Sumo(num_envs=2), Sumo(num_envs=2)
    try:
        first, second = run(a, 7, 50), run(b, 7, 50)
        for x, y in zip(first, second, strict=True):
            np.testing.assert_array_equal(x, y)
        other = run(b, 8, 1)
        assert not np.array_equal(first[0], other[0])
    finally:
        a.close()
        b.close()


@pytest.mark.skipif("batch" not in AVAILABLE_BACKENDS, reason="mujoco.batch is not installed")
@pytest.mark.parametrize("body", ["ant", "humanoid"])
def test_batch_backend_equals_loop_backend(body):
    steps = 40 if body == "ant" else 10
    fast = YouShallNotPass(num_envs=3, body=body, backend="batch", nthread=2)
    slow = YouShallNotPass(num_envs=3, body=body, backend="loop")
    try:
        assert fast.backend == "batch" and slow.backend == "loop"
        for x, y in zip(run(fast, 3, steps), run(slow, 3, steps), strict=True):
            np.testing.assert_array_equal(x, y)
        for x, y in zip(fast.get_state(), slow.get_state(), strict=True):
            np.testing.assert_array_equal(x, y)
    finally:
        fast.close()
        slow.close()


@pytest.mark.skipif("rollout" not in AVAILABLE_BACKENDS, reason="mujoco.rollout is missing")
@pytest.mark.parametrize("body", ["ant", "humanoid"])
def test_rollout_backend_matches_loop_backend(body):
    # rollout starts each action step's solver cold (it returns no warm start), so states agree
    # to solver precision rather than bit for bit; outcomes and rewards agree exactly.
    steps = 30 if body == "ant" else 8
    fast = Sumo(num_envs=3, body=body, backend="rollout", nthread=2)
    slow = Sumo(num_envs=3, body=body, backend="loop")
    try:
        assert fast.backend == "rollout"
        for x, y in zip(run(fast, 5, steps), run(slow, 5, steps), strict=True):
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-4)
        for x, y in zip(fast.get_state(), slow.get_state(), strict=True):
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-6)
    finally:
        fast.close()
        slow.close()


def test_timeout_auto_reset_and_final_obs():
    game = Sumo(num_envs=2, max_steps=3)
    try:
        game.reset(0)
        rng = np.random.default_rng(0)
        zeros = [np.zeros((2, 8), np.float32)] * 2
        for _ in range(2):
            result = game.step(*zeros)
            assert not result.done.any()
            assert result.final_obs[0] is result.obs[0] or np.array_equal(
                result.final_obs[0], result.obs[0]
            )
        last = game.step(*random_actions(game, rng))
        assert last.truncated.all() and not last.terminated.any()
        assert np.all(last.outcome == TIE)
        np.testing.assert_array_equal(last.reward[0], 0.0)
        time = game.layouts[0].index("time")
        # The final observation is the last one of the old episode (no time left), while obs is
        # the first of the new episode (all the time left).
        np.testing.assert_allclose(last.final_obs[0][:, time], 0.0)
        np.testing.assert_allclose(last.obs[0][:, time], 1.0)
        assert not np.array_equal(last.final_obs[1], last.obs[1])
    finally:
        game.close()


def test_ysnp_timeout_is_a_blocker_win():
    game = YouShallNotPass(num_envs=2, max_steps=1)
    try:
        game.reset(0)
        result = game.step(np.zeros((2, 8)), np.zeros((2, 8)))
        assert result.truncated.all() and np.all(result.outcome == WIN_1)
        np.testing.assert_array_equal(result.reward[0], -1.0)
        np.testing.assert_array_equal(result.reward[1], 1.0)
    finally:
        game.close()


def shift_torso(
    game, env: int, seat: int, dx: float = 0.0, dy: float = 0.0, flip: bool = False
) -> None:
    """Move one seat's whole body in one environment (world frame), or turn it on its back."""
    qpos, qvel = game.get_state()
    start = game.arena.qpos[seat].start
    qpos[env, start] += dx
    qpos[env, start + 1] += dy
    if flip:  # half a turn about x: an ant's torso sphere then rests on the floor, legs up
        qpos[env, start + 2] = 0.3
        qpos[env, start + 3 : start + 7] = [0.0, 1.0, 0.0, 0.0]
    game.set_state([env], qpos[env], np.zeros_like(qvel[env]))


def test_ysnp_outcomes(ysnp):
    # env 0: runner beyond the line; env 1: runner fallen over; env 2: untouched.
    shift_torso(ysnp, 0, 0, dx=YouShallNotPass.finish_x + 2.0)
    shift_torso(ysnp, 1, 0, flip=True)
    zeros = np.zeros((3, 8), np.float32)
    result = ysnp.step(zeros, zeros)
    assert result.outcome.tolist() == [WIN_0, WIN_1, ONGOING]
    assert result.terminated.tolist() == [True, True, False]
    assert not result.truncated.any()
    np.testing.assert_array_equal(result.reward[0], [1.0, -1.0, 0.0])
    np.testing.assert_array_equal(result.reward[1], [-1.0, 1.0, 0.0])
    # The finished envs were reset: the runner is back behind the line.
    assert np.all(ysnp.torso(0)[:2, 0] < 0)
    # The runner's final observation says it stood past the line (negative distance left).
    task = ysnp.layouts[0].index("task")
    assert result.final_obs[0][0, task][0] < 0 < result.obs[0][0, task][0]


def test_sumo_outcomes(sumo):
    # env 0: seat 0 pushed out of the ring; env 1: seat 1 fallen; env 2: both out -> tie.
    shift_torso(sumo, 0, 0, dy=sumo.radius + 1.0)
    shift_torso(sumo, 1, 1, flip=True)
    shift_torso(sumo, 2, 0, dx=-sumo.radius)
    shift_torso(sumo, 2, 1, dx=sumo.radius)
    zeros = np.zeros((3, 8), np.float32)
    result = sumo.step(zeros, zeros)
    assert result.outcome.tolist() == [WIN_1, WIN_0, TIE]
    assert result.terminated.all() and not result.truncated.any()
    np.testing.assert_array_equal(result.reward[0], [-1.0, 1.0, 0.0])
    np.testing.assert_array_equal(result.reward[1], [1.0, -1.0, 0.0])


def test_shaping_rewards_progress():
    game = YouShallNotPass(num_envs=2, shaping=1.0)
    try:
        game.reset(0)
        before = game.torso(0)[:, 0]
        result = game.step(np.zeros((2, 8)), np.zeros((2, 8)))
        progress = game.torso(0)[:, 0] - before
        np.testing.assert_allclose(result.reward[0], progress, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(result.reward[1], -progress, rtol=1e-5, atol=1e-7)
    finally:
        game.close()


def test_bad_actions_raise(ysnp):
    good = np.zeros((3, 8), np.float32)
    with pytest.raises(GameError, match="shape"):
        ysnp.step(np.zeros((3, 7)), good)
    with pytest.raises(GameError, match="NaN"):
        bad = good.copy()
        bad[1, 2] = np.nan
        ysnp.step(good, bad)
    # Out-of-range actions are clipped, not rejected.
    ysnp.step(good + 5.0, good - 5.0)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"body": "spider"},
        {"frame_skip": 0},
        {"max_steps": -3},
        {"nthread": 0},
        {"backend": "gpu"},
        {"backend": "rollout", "nthread": -1},
        {"shaping": float("nan")},
    ],
)
def test_bad_arguments_raise(kwargs):
    with pytest.raises(GameError):
        Sumo(num_envs=1, **kwargs)


def test_registry_and_describe():
    game = make("sumo", num_envs=4, seed=0)
    try:
        assert isinstance(game, Sumo) and game.num_envs == 4
        info = game.describe()
        assert info["body"] == "ant" and info["layouts"][0]["opponent"] == [27, 69]
        result = game.step(np.zeros((4, 8)), np.zeros((4, 8)))
        assert result.obs[0].shape == (4, 73)
    finally:
        game.close()
    with pytest.raises(GameError, match="unknown body"):
        make("you_shall_not_pass", num_envs=1, seed=0, body="cheetah")


def test_render_returns_image_or_none(ysnp):
    image = ysnp.render(0)
    assert image is None or (image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8)
    # A failure is remembered: the second call answers at once, the same way.
    again = ysnp.render(1)
    assert (image is None) == (again is None)
    with pytest.raises(GameError):
        ysnp.render(5)


def test_render_with_egl_in_a_subprocess():
    # MUJOCO_GL must be set before MuJoCo is imported, hence a fresh interpreter.
    import os
    import subprocess
    import sys

    code = (
        "from robustrl.games.mujoco_games import Sumo\n"
        "g = Sumo(num_envs=2); g.reset(0)\n"
        "a = g.render(1); b = g.render(0, width=64, height=48)\n"
        "print('none' if a is None else f'{a.shape} {b.shape} {a.dtype} {int(a.std() > 1)}')\n"
        "g.close()\n"
    )
    env = {**os.environ, "MUJOCO_GL": "egl"}
    proc = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    if proc.returncode != 0 or proc.stdout.strip() == "none":
        pytest.skip("no EGL here")
    assert proc.stdout.strip() == "(360, 480, 3) (48, 64, 3) uint8 1"


@pytest.mark.parametrize("backend", AVAILABLE_BACKENDS)
@pytest.mark.parametrize("body", ["ant", "humanoid"])
@pytest.mark.parametrize("cls", [YouShallNotPass, Sumo], ids=["ysnp", "sumo"])
def test_mujoco_games_pass_check_game_on_every_backend(cls, body, backend):
    # Short episodes (max_steps=30) so that every backend crosses timeouts and automatic resets.
    from robustrl.games.testing import check_game

    game = cls(num_envs=3, body=body, backend=backend, max_steps=30, shaping=0.5, nthread=2)
    assert game.backend == backend
    check_game(game, seed=1)
