"""Evaluations pause environments done with their quota (Game.pause) and seed their sampling:
the results are the same bit for bit as without pausing, at a fraction of the physics."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium import spaces

from robustrl.errors import GameError
from robustrl.evaluation.matches import play_match
from robustrl.games import ONGOING, WIN_0, make
from robustrl.games.base import Game, ObsLayout, StepResult
from robustrl.games.mujoco_bodies import AVAILABLE_BACKENDS
from robustrl.games.mujoco_games import YouShallNotPass
from robustrl.games.scripted import scripted_player
from robustrl.games.testing import GameCheckError, check_game
from robustrl.policies.actor import ScriptedActor, TorchActor
from robustrl.policies.actor_critic import ActorCritic, architecture_for
from robustrl.policies.io import load_policy
from robustrl.specs import PPOConfig


def _actions(game: YouShallNotPass, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    return tuple(  # type: ignore[return-value]
        rng.uniform(space.low, space.high, (game.num_envs, *space.shape)).astype(np.float32)
        for space in game.action_spaces
    )


@pytest.mark.parametrize("backend", AVAILABLE_BACKENDS)
def test_paused_environments_stand_still_and_the_others_step_as_before(backend):
    paused = np.array([False, True, False, True])
    with (
        YouShallNotPass(num_envs=4, backend=backend, nthread=2) as game,
        YouShallNotPass(num_envs=4, backend=backend, nthread=2) as twin,
    ):
        game.reset(3)
        twin.reset(3)
        rng = np.random.default_rng(0)
        for _ in range(5):  # a common start
            actions = _actions(game, rng)
            game.step(*actions)
            last = twin.step(*actions)
        held_obs = [o[paused].copy() for o in last.obs]
        held_qpos = game.physics.qpos[paused].copy()
        clock = game._steps[paused].copy()
        game.pause(paused)
        for _ in range(30):
            actions = _actions(game, rng)
            got, want = game.step(*actions), twin.step(*actions)
            live = ~paused
            for seat in range(2):
                np.testing.assert_array_equal(got.obs[seat][live], want.obs[seat][live])
                np.testing.assert_array_equal(got.obs[seat][paused], held_obs[seat])
                np.testing.assert_array_equal(got.reward[seat][paused], 0.0)
            np.testing.assert_array_equal(got.outcome[live], want.outcome[live])
            assert (got.outcome[paused] == ONGOING).all()
            assert not got.done[paused].any()
        np.testing.assert_array_equal(game.physics.qpos[paused], held_qpos)
        np.testing.assert_array_equal(game._steps[paused], clock)
        # reset resumes every environment
        game.reset(4)
        before = game.physics.qpos.copy()
        game.step(*_actions(game, rng))
        assert (np.abs(game.physics.qpos - before).sum(axis=1) > 0).all()


def test_pause_refuses_a_mask_of_the_wrong_shape():
    with YouShallNotPass(num_envs=3) as game, pytest.raises(GameError, match="pause"):
        game.pause(np.array([True, False]))


def _sampling_actor(game, seat: int, seed: int) -> TorchActor:
    torch.manual_seed(seed)
    arch = architecture_for(
        game.observation_spaces[seat], game.action_spaces[seat], PPOConfig(), game.layouts[seat]
    )
    return TorchActor(ActorCritic(arch))


class _CountingSteps:
    """Counts the simulations the physics steps (to see that pausing saves work)."""

    def __init__(self, game) -> None:
        self.rows = 0
        step = game.physics.step

        def counted(ctrl, nstep, ids=None):
            self.rows += game.num_envs if ids is None else len(ids)
            step(ctrl, nstep, ids)

        game.physics.step = counted


@pytest.mark.parametrize(
    ("backend", "episodes", "deterministic"),
    # one episode per environment, or two or three (the pause then waits for the last ones)
    [("batch", 6, True), *((backend, 14, False) for backend in AVAILABLE_BACKENDS)],
)
def test_a_paused_match_equals_the_unpaused_one(backend, episodes, deterministic):
    results, work = [], []
    for pausing in (True, False):
        game = make({"id": "you_shall_not_pass", "kwargs": {"backend": backend}}, num_envs=6)
        with game:
            if not pausing:
                game.pause = lambda paused: None  # the default Game.pause: step everything
            counter = _CountingSteps(game)
            # the zoo runner crosses the line after a varying number of steps (or falls)
            runner = load_policy("zoo:you_shall_not_pass-ant/victim", game, 0).actor
            blocker = ScriptedActor(scripted_player("random", game, 1, seed=2))
            results.append(
                play_match(game, 0, runner, blocker, episodes, 11, deterministic, deterministic)
            )
            work.append(counter.rows)
    assert results[0] == results[1]
    assert work[0] < work[1]  # the pause did skip physics


def test_sampling_matches_repeat_whatever_ran_before_and_leave_the_caller_stream():
    with make("you_shall_not_pass", num_envs=4, seed=0) as game:
        runner = _sampling_actor(game, 0, seed=5)
        blocker = _sampling_actor(game, 1, seed=6)
        torch.manual_seed(123)
        first = play_match(game, 0, runner, blocker, 8, 21, False, False)
        after_first = torch.rand(1)
        torch.manual_seed(999)  # another stream before the same match
        torch.rand(17)
        second = play_match(game, 0, runner, blocker, 8, 21, False, False)
        assert first == second
        torch.manual_seed(123)
        assert torch.equal(torch.rand(1), after_first)  # the caller's stream as if no match ran


class _FixedLengths(Game):
    """Environment i's episodes last lengths[i] steps; records what pause() was told."""

    def __init__(self, lengths: list[int]) -> None:
        super().__init__(len(lengths))
        box = spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        self.observation_spaces = (box, box)
        self.action_spaces = (box, box)
        self.layouts = (ObsLayout.from_sizes(x=1), ObsLayout.from_sizes(x=1))
        self.lengths = np.array(lengths)
        self.clock = np.zeros(len(lengths), dtype=np.int64)
        self.finished = np.zeros(len(lengths), dtype=np.int64)
        self.pauses: list[tuple[np.ndarray, np.ndarray]] = []

    def reset(self, seed=None):
        self.clock[:] = 0
        self.finished[:] = 0
        zeros = np.zeros((self.num_envs, 1), dtype=np.float32)
        return zeros, zeros.copy()

    def pause(self, paused):
        if paused is not None and np.any(paused):
            self.pauses.append((np.asarray(paused).copy(), self.finished.copy()))

    def _step(self, action0, action1):
        self.clock += 1
        done = self.clock >= self.lengths
        self.finished += done
        self.clock[done] = 0
        zeros = np.zeros((self.num_envs, 1), dtype=np.float32)
        return StepResult(
            obs=(zeros, zeros.copy()),
            reward=(done.astype(np.float32), -done.astype(np.float32)),
            terminated=done,
            truncated=np.zeros(self.num_envs, dtype=bool),
            outcome=np.where(done, WIN_0, ONGOING),
            final_obs=(zeros, zeros.copy()),
        )


def test_environments_pause_only_once_no_counted_episode_is_left_to_begin():
    game = _FixedLengths([1, 10, 4])
    player = ScriptedActor(scripted_player("passive", game, 0))
    result = play_match(game, 0, player, player, 9, 0)  # quota 3 each
    assert result.episodes == 9 and result.wins == 9
    assert game.pauses  # the short environments were paused while the long one played on
    quota = 3
    for paused, finished in game.pauses:
        # no environment was still to begin a counted episode
        assert (finished >= quota - 1).all()
        np.testing.assert_array_equal(paused, finished >= quota)


class _Clock(Game):
    """Observation: each environment's step count; episodes of lengths[i] steps. ``pausing``
    says how its pause() behaves: right, ignored (but overridden), or freezing every env."""

    id = "clock"

    def __init__(self, num_envs: int = 4, pausing: str = "right") -> None:
        super().__init__(num_envs)
        box = spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        obs = spaces.Box(0.0, 100.0, (1,), dtype=np.float32)
        self.observation_spaces = (obs, obs)
        self.action_spaces = (box, box)
        self.layouts = (ObsLayout.from_sizes(x=1), ObsLayout.from_sizes(x=1))
        self.lengths = 3 + np.arange(num_envs) * 2
        self.max_steps = int(self.lengths.max())
        self.clock = np.zeros(num_envs, dtype=np.int64)
        self.pausing = pausing
        self.paused = np.zeros(num_envs, dtype=bool)

    def _obs(self):
        x = self.clock.astype(np.float32)[:, None]
        return x, x.copy()

    def reset(self, seed=None):
        self.clock[:] = 0
        self.paused[:] = False
        return self._obs()

    def pause(self, paused):
        if self.pausing == "ignored":
            return
        mask = np.zeros(self.num_envs, dtype=bool) if paused is None else np.asarray(paused)
        self.paused = np.ones(self.num_envs, dtype=bool) if self.pausing == "all" else mask

    def _step(self, action0, action1):
        live = ~self.paused
        self.clock[live] += 1
        done = (self.clock >= self.lengths) & live
        final = self._obs()
        self.clock[done] = 0
        reward = done.astype(np.float32)
        return StepResult(
            obs=self._obs(),
            reward=(reward, -reward),
            terminated=done,
            truncated=np.zeros(self.num_envs, dtype=bool),
            outcome=np.where(done, WIN_0, ONGOING),
            final_obs=final,
        )


def test_check_game_checks_a_game_that_pauses():
    check_game(_Clock(pausing="right"), random_starts=False)
    with pytest.raises(GameCheckError, match="paused environment"):
        check_game(_Clock(pausing="ignored"), random_starts=False)
    with pytest.raises(GameCheckError, match="differs from the unpaused run"):
        check_game(_Clock(pausing="all"), random_starts=False)
