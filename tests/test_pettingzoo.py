"""PettingZoo views of robustrl games and the adapter that turns PettingZoo envs into Games."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.test import parallel_api_test, parallel_seed_test

import robustrl.games as games
from robustrl.errors import GameError
from robustrl.games import ONGOING, TIE, WIN_0, WIN_1, Game, ObsLayout, StepResult
from robustrl.games.pettingzoo_adapter import PettingZooGame
from robustrl.games.pettingzoo_view import ParallelView

PUSH = "mpe2.simple_push_v3:parallel_env"
PUSH_AEC = "mpe2.simple_push_v3:env"
CONTINUOUS = {"continuous_actions": True}


# -- a small batched game, so the view is tested without the built-in games -------------------


class CountdownGame(Game):
    """Seat 0 wins by playing an action above 0.5 three steps in a row; five steps is a tie.

    Observation per seat: (steps taken, a random number drawn at reset, own seat index).
    Seat 0 has a Box action, seat 1 a Discrete(3) one (ignored), to exercise both kinds.
    """

    id = "countdown"
    seat_names = ("alpha", "beta")
    symmetric = False

    def __init__(self, num_envs: int = 1) -> None:
        super().__init__(num_envs)
        box = spaces.Box(-np.inf, np.inf, (3,), np.float32)
        self.observation_spaces = (box, spaces.Box(-np.inf, np.inf, (3,), np.float32))
        self.action_spaces = (spaces.Box(-1.0, 1.0, (1,), np.float32), spaces.Discrete(3))
        self.layouts = (ObsLayout.from_sizes(t=1, noise=1, seat=1),) * 2
        self.max_steps = 5
        self.t = np.zeros(num_envs, dtype=np.int64)
        self.streak = np.zeros(num_envs, dtype=np.int64)
        self.noise = np.zeros(num_envs, dtype=np.float32)
        self.rng = np.random.default_rng()
        self.rendered: list[int] = []

    def _observe(self) -> tuple[np.ndarray, np.ndarray]:
        return tuple(  # type: ignore[return-value]
            np.stack([self.t, self.noise, np.full(self.num_envs, seat)], axis=1).astype(np.float32)
            for seat in (0, 1)
        )

    def _restart(self, envs: np.ndarray) -> None:
        self.t[envs] = 0
        self.streak[envs] = 0
        self.noise[envs] = self.rng.random(int(envs.sum()))

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        self.rng = np.random.default_rng(seed)
        self._restart(np.ones(self.num_envs, dtype=bool))
        return self._observe()

    def _step(self, action0: np.ndarray, action1: np.ndarray) -> StepResult:
        self.t += 1
        self.streak = np.where(action0[:, 0] > 0.5, self.streak + 1, 0)
        terminated = self.streak >= 3
        truncated = ~terminated & (self.t >= self.max_steps)
        outcome = np.where(terminated, WIN_0, np.where(truncated, TIE, ONGOING)).astype(np.int8)
        reward0 = np.where(terminated, 1.0, 0.0).astype(np.float32)
        final = self._observe()
        self._restart(terminated | truncated)
        return StepResult(
            self._observe(), (reward0, -reward0), terminated, truncated, outcome, final
        )

    def render(self, env_index: int = 0) -> np.ndarray:
        self.rendered.append(env_index)
        return np.full((4, 6, 3), 7, dtype=np.uint8)


@pytest.fixture
def countdown(monkeypatch: pytest.MonkeyPatch) -> type[CountdownGame]:
    """Make the registry build CountdownGame for the built-in id 'pong'."""
    monkeypatch.setattr(games, "resolve", lambda path: CountdownGame)
    return CountdownGame


def play(view: ParallelView, action0: float, action1: int = 0) -> list[tuple[Any, ...]]:
    """Step the view until its episode ends; returns every step's 5-tuple."""
    steps = []
    while view.agents:
        steps.append(view.step({"alpha": np.array([action0], np.float32), "beta": action1}))
    return steps


def test_view_of_a_small_game_passes_the_parallel_api_test(countdown: type) -> None:
    view = ParallelView(games.game_spec("pong"))
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # the API test reports problems as warnings
        parallel_api_test(view, num_cycles=20)
    parallel_seed_test(lambda: ParallelView("pong"), num_cycles=20)
    assert view.possible_agents == ["alpha", "beta"]
    assert view.metadata["is_parallelizable"] is True
    assert view.metadata["render_modes"] == ["rgb_array"]
    assert view.observation_space("alpha") is view.observation_space("alpha")
    assert view.action_space("beta") is view.action_space("beta")
    assert view.action_space("beta") == spaces.Discrete(3)


def test_view_returns_final_observation_and_outcome_at_episode_end(countdown: type) -> None:
    view = ParallelView("pong")
    obs, infos = view.reset(seed=4)
    assert set(obs) == set(infos) == {"alpha", "beta"}
    np.testing.assert_array_equal(obs["alpha"][[0, 2]], [0.0, 0.0])
    np.testing.assert_array_equal(obs["beta"][[0, 2]], [0.0, 1.0])
    steps = play(view, action0=0.9)
    assert len(steps) == 3
    last_obs, rewards, terms, truncs, infos = steps[-1]
    # the game already reset itself; the view hands out the true last observation (t = 3)
    assert last_obs["alpha"][0] == 3.0 and last_obs["beta"][0] == 3.0
    assert view.game._observe()[0][0, 0] == 0.0
    assert rewards == {"alpha": 1.0, "beta": -1.0}
    assert terms == {"alpha": True, "beta": True}
    assert truncs == {"alpha": False, "beta": False}
    assert infos == {"alpha": {"outcome": "win_0"}, "beta": {"outcome": "win_0"}}
    assert view.agents == []
    for _, _, _, _, info in steps[:-1]:
        assert info == {"alpha": {}, "beta": {}}
    with pytest.raises(GameError, match="call reset"):
        view.step({"alpha": np.array([0.0], np.float32), "beta": 0})

    view.reset()
    steps = play(view, action0=0.0)
    assert len(steps) == 5
    _, _, terms, truncs, infos = steps[-1]
    assert not any(terms.values()) and all(truncs.values())
    assert infos["alpha"] == {"outcome": "tie"}


def test_view_max_cycles_truncates_as_a_tie(countdown: type) -> None:
    view = ParallelView("pong")
    assert view.max_cycles == 5
    view.max_cycles = 2
    view.reset(seed=0)
    steps = play(view, action0=0.9)
    assert len(steps) == 2
    _, _, terms, truncs, infos = steps[-1]
    assert truncs == {"alpha": True, "beta": True} and not any(terms.values())
    assert infos["beta"] == {"outcome": "tie"}
    obs, _ = view.reset()
    assert obs["alpha"][0] == 0.0  # the game was restarted, not left mid-episode


def test_view_seeding_is_reproducible(countdown: type) -> None:
    def noises(view: ParallelView, seed: int) -> list[float]:
        out = [float(view.reset(seed=seed)[0]["alpha"][1])]
        out += [float(view.reset()[0]["alpha"][1]) for _ in range(3)]
        return out

    a, b = ParallelView("pong"), ParallelView("pong")
    assert noises(a, 11) == noises(b, 11)
    assert noises(a, 11) != noises(a, 12)
    assert len(set(noises(a, 11))) == 4  # unseeded resets after a seeded one still vary


def test_view_rejects_bad_actions_naming_the_agent(countdown: type) -> None:
    view = ParallelView("pong")
    with pytest.raises(GameError, match="before reset"):
        view.step({"alpha": np.zeros(1, np.float32), "beta": 0})
    view.reset(seed=0)
    good = {"alpha": np.zeros(1, np.float32), "beta": 1}
    with pytest.raises(GameError, match="no action given for agent 'beta'"):
        view.step({"alpha": good["alpha"]})
    with pytest.raises(GameError, match="unknown agents gamma"):
        view.step({**good, "gamma": 0})
    with pytest.raises(GameError, match=r"agent 'alpha'.*shape \(1,\)"):
        view.step({**good, "alpha": np.zeros(2, np.float32)})
    with pytest.raises(GameError, match=r"agent 'alpha'.*NaN"):
        view.step({**good, "alpha": np.array([np.nan], np.float32)})
    with pytest.raises(GameError, match=r"agent 'beta'.*whole numbers"):
        view.step({**good, "beta": 0.5})
    with pytest.raises(GameError, match=r"agent 'beta'.*\[0, 3\)"):
        view.step({**good, "beta": 3})
    with pytest.raises(GameError, match="unknown agent 'gamma'"):
        view.action_space("gamma")
    # nothing was stepped by the rejected calls
    obs, *_ = view.step(good)
    assert obs["alpha"][0] == 1.0


def test_view_render_modes(countdown: type) -> None:
    assert ParallelView("pong").render() is None
    view = ParallelView("pong", render_mode="rgb_array")
    frame = view.render()
    assert frame is not None and frame.shape == (4, 6, 3)
    assert view.game.rendered == [0]
    with pytest.raises(GameError, match="render_mode"):
        ParallelView("pong", render_mode="human")


# -- the built-in games (run once their modules exist) ---------------------------------------


def _api_test(env: ParallelEnv, num_cycles: int) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        parallel_api_test(env, num_cycles=num_cycles)
    obs, _ = env.reset(seed=0)
    for agent in env.possible_agents:
        assert env.observation_space(agent).contains(obs[agent])


def test_pong_view_passes_the_parallel_api_test() -> None:
    pytest.importorskip("robustrl.games.pong")
    env = games.pettingzoo_env("pong")
    assert env.possible_agents == ["player_0", "player_1"]
    assert env.observation_space("player_0").shape == (13,)
    assert env.action_space("player_1").shape == (2,)
    _api_test(env, num_cycles=500)
    parallel_seed_test(lambda: games.pettingzoo_env("pong"), num_cycles=100)


def test_pong_view_renders_rgb() -> None:
    pytest.importorskip("robustrl.games.pong")
    env = games.pettingzoo_env("pong", render_mode="rgb_array")
    env.reset(seed=0)
    env.step({agent: env.action_space(agent).sample() for agent in env.agents})
    frame = env.render()
    assert isinstance(frame, np.ndarray)
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.shape[0] > 0 and frame.shape[1] > 0


@pytest.mark.parametrize(
    ("game", "seats"),
    [("you_shall_not_pass", ["runner", "blocker"]), ("sumo", None)],
)
def test_mujoco_views_pass_the_parallel_api_test(game: str, seats: list[str] | None) -> None:
    pytest.importorskip("robustrl.games.mujoco_games")
    env = games.pettingzoo_env(game, body="ant")
    try:
        if seats is not None:
            assert env.possible_agents == seats
        _api_test(env, num_cycles=600)  # longer than an episode (500 steps for the ant)
        env.reset(seed=1)
        steps = 0
        while env.agents:
            *_, infos = env.step({a: env.action_space(a).sample() for a in env.agents})
            steps += 1
        assert 1 <= steps <= env.game.max_steps
        assert {info["outcome"] for info in infos.values()} < {"win_0", "win_1", "tie"}
    finally:
        env.close()
    parallel_seed_test(lambda: games.pettingzoo_env(game, body="ant"), num_cycles=15)


# -- the adapter -------------------------------------------------------------------------------


def push(num_envs: int = 8, seed: int | None = 0, path: str = PUSH, **kwargs: Any) -> Game:
    game = {"id": path, "trust": True}
    return games.make(game, num_envs=num_envs, seed=seed, **{**CONTINUOUS, **kwargs})


def uniform_actions(rng: np.random.Generator, game: Game) -> tuple[np.ndarray, np.ndarray]:
    return tuple(  # type: ignore[return-value]
        rng.uniform(0.0, 1.0, (game.num_envs, *space.shape)).astype(np.float32)
        for space in game.action_spaces
    )


def test_adapter_wraps_simple_push() -> None:
    game = push()
    assert isinstance(game, PettingZooGame)
    assert game.seat_names == ("adversary_0", "agent_0")
    assert game.max_steps == 25
    assert game.symmetric is False
    assert [s.shape for s in game.observation_spaces] == [(8,), (19,)]
    assert all(isinstance(s, spaces.Box) and s.dtype == np.float32 for s in game.observation_spaces)
    assert all(isinstance(s, spaces.Box) and s.shape == (5,) for s in game.action_spaces)
    assert [layout.names for layout in game.layouts] == [("all",), ("all",)]
    assert game.layouts[1].index("all") == slice(0, 19)
    described = game.describe()
    assert described["id"] == PUSH and described["num_envs"] == 8
    assert described["layouts"] == [{"all": [0, 8]}, {"all": [0, 19]}]

    obs0, obs1 = game.reset(seed=1)
    assert obs0.shape == (8, 8) and obs1.shape == (8, 19)
    assert obs0.dtype == obs1.dtype == np.float32
    assert not np.array_equal(obs0[0], obs0[1])  # each copy has its own derived seed

    rng = np.random.default_rng(0)
    returns = np.zeros((2, 8))
    for t in range(1, 26):
        result = game.step(*uniform_actions(rng, game))
        assert [r.dtype for r in result.reward] == [np.float32, np.float32]
        assert [r.shape for r in result.reward] == [(8,), (8,)]
        assert result.obs[0].shape == (8, 8) and result.final_obs[1].shape == (8, 19)
        returns += np.stack(result.reward)
        if t < 25:
            assert not result.done.any()
            assert (result.outcome == ONGOING).all()
            np.testing.assert_array_equal(result.final_obs[0], result.obs[0])
            assert np.abs(result.reward[1]).sum() > 0
    # max_cycles = 25: every copy is truncated, scored by episode returns, and reset
    assert result.truncated.all() and not result.terminated.any()
    expected = np.where(
        returns[0] > returns[1], WIN_0, np.where(returns[1] > returns[0], WIN_1, TIE)
    )
    np.testing.assert_array_equal(result.outcome, expected)
    for seat in (0, 1):
        assert (np.abs(result.final_obs[seat] - result.obs[seat]).max(axis=1) > 0).all()
    # the next episode runs its full length again
    for _ in range(24):
        assert not game.step(*uniform_actions(rng, game)).done.any()
    assert game.step(*uniform_actions(rng, game)).truncated.all()
    game.close()


def test_adapter_same_seed_same_episodes() -> None:
    def run(seed: int) -> list[np.ndarray]:
        game, rng = push(num_envs=3, seed=None), np.random.default_rng(5)
        seen = [np.concatenate(game.reset(seed=seed), axis=1)]
        for _ in range(30):  # crosses the automatic reset at step 25
            result = game.step(*uniform_actions(rng, game))
            seen.append(np.concatenate(result.obs, axis=1))
            seen.append(np.concatenate(result.final_obs, axis=1))
        return seen

    first, again, other = run(7), run(7), run(8)
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(first[0], other[0])
    # the second episode starts from a fresh seed, not a replay of the first
    assert not np.array_equal(first[0], first[2 * 25 - 1])


def test_adapter_accepts_the_aec_form() -> None:
    aec = push(num_envs=4, seed=None, path=PUSH_AEC)
    par = push(num_envs=4, seed=None, path=PUSH)
    assert aec.seat_names == par.seat_names
    assert aec.observation_spaces == par.observation_spaces
    assert aec.max_steps == 25
    for a, b in zip(aec.reset(seed=3), par.reset(seed=3), strict=True):
        np.testing.assert_array_equal(a, b)
    rng = np.random.default_rng(1)
    for _ in range(25):
        actions = uniform_actions(rng, par)
        ra, rb = aec.step(*actions), par.step(*actions)
        np.testing.assert_allclose(ra.reward[0], rb.reward[0], rtol=1e-6)
    assert ra.truncated.all() and (ra.outcome != ONGOING).all()


def test_make_with_obs_slices_gives_the_named_layout() -> None:
    spec = {"id": PUSH, "kwargs": CONTINUOUS, "obs_slices": {"self": (0, 2), "opponent": (4, 6)}}
    game = games.make(spec, num_envs=8, trust=True)
    assert game.num_envs == 8
    for layout, size in zip(game.layouts, (8, 19), strict=True):
        assert layout.size == size
        assert layout.names == ("self", "opponent")
        assert layout.index("opponent") == slice(4, 6)
        np.testing.assert_array_equal(np.flatnonzero(layout.mask("opponent")), [4, 5])
    assert game.describe()["layouts"][1] == {"self": [0, 2], "opponent": [4, 6]}


@pytest.mark.parametrize(
    ("path", "message"),
    [
        ("no_such_module_xyz:env", "cannot import module 'no_such_module_xyz'"),
        ("mpe2.simple_push_v3:no_such_factory", "has no attribute 'no_such_factory'"),
        ("builtins:dict", "returned dict, not a PettingZoo ParallelEnv or AECEnv"),
        ("math:pi", "is not callable"),
        ("mpe2.simple_adversary_v3:parallel_env", "exactly two agents.*has 3"),
        ("missing_colon", "import path 'module:factory'"),
    ],
)
def test_adapter_rejects_bad_import_paths(path: str, message: str) -> None:
    with pytest.raises(GameError, match=message):
        PettingZooGame.from_import_path(path, num_envs=2)


def test_make_turns_bad_external_games_into_game_errors() -> None:
    with pytest.raises(GameError, match="exactly two agents"):
        games.make(
            {"id": "mpe2.simple_adversary_v3:parallel_env", "kwargs": {"N": 2}, "trust": True},
            num_envs=2,
        )
    with pytest.raises(GameError, match=r"building the environment failed.*bogus"):
        games.make(PUSH, num_envs=2, trust=True, bogus=1)


@pytest.mark.parametrize(
    ("slices", "message"),
    [
        ({"opponent": (4, 12)}, r"seat 0 \(adversary_0\).*\[4, 12\) does not fit .* size 8"),
        ({"a": (0, 4), "b": (3, 6)}, "'b' overlaps"),
    ],
)
def test_adapter_rejects_slices_that_do_not_fit(slices: dict, message: str) -> None:
    with pytest.raises(GameError, match=message):
        PettingZooGame.from_import_path(PUSH, 2, obs_slices=slices, env_kwargs=CONTINUOUS)


def test_adapter_discrete_actions() -> None:
    game = games.make(PUSH, num_envs=8, seed=0, trust=True)  # continuous_actions defaults to False
    assert game.action_spaces == (spaces.Discrete(5), spaces.Discrete(5))
    rng = np.random.default_rng(0)
    before = game.reset(seed=0)
    result = game.step(rng.integers(0, 5, 8), np.full(8, 4, dtype=np.int32))
    assert result.obs[1].shape == (8, 19) and result.reward[0].dtype == np.float32
    assert not np.array_equal(result.obs[1], before[1])
    game.step(np.arange(8) % 5, np.zeros(8))  # whole-number floats are integers too
    with pytest.raises(GameError, match="seat 0: discrete actions must be whole numbers"):
        game.step(np.full(8, 0.5), np.zeros(8, dtype=np.int64))
    with pytest.raises(GameError, match=r"seat 1: discrete actions must lie in \[0, 5\)"):
        game.step(np.zeros(8, dtype=np.int64), np.full(8, 5))
    with pytest.raises(GameError, match="shape"):
        game.step(np.zeros((8, 5)), np.zeros(8, dtype=np.int64))


def test_adapter_renders_when_asked() -> None:
    game = push(num_envs=2, render_mode="rgb_array")
    frame = game.render(1)
    assert frame is not None and frame.ndim == 3 and frame.shape[2] == 3
    assert push(num_envs=1).render(0) is None
    with pytest.raises(GameError, match="env_index"):
        game.render(2)


# -- the adapter on hand-made PettingZoo envs ------------------------------------------------


class Duel(ParallelEnv):
    """Two agents press buttons; the first to press 1 is rewarded and the episode terminates.

    ``ending`` picks how the episode ends: "flags" (terminations), "vanish" (agents removed
    without flags). ``obs_space`` replaces the observation space.
    """

    metadata = {"name": "duel", "is_parallelizable": True}  # noqa: RUF012 - PettingZoo's API

    def __init__(self, ending: str = "flags", obs_space: spaces.Space | None = None) -> None:
        self.possible_agents = ["left", "right"]
        self.agents: list[str] = []
        self.ending = ending
        self._obs_space = obs_space or spaces.Box(0.0, 10.0, (2, 2), np.float32)
        self._act_space = spaces.Discrete(2)
        self.t = 0

    def observation_space(self, agent: str) -> spaces.Space:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Space:
        return self._act_space

    def _obs(self) -> dict[str, np.ndarray]:
        return {a: np.full((2, 2), self.t + k, np.float32) for k, a in enumerate(self.agents)}

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        self.agents, self.t = list(self.possible_agents), 0
        return self._obs(), {a: {} for a in self.agents}

    def step(self, actions: dict[str, int]) -> tuple[dict, ...]:
        assert all(type(a) is int for a in actions.values())  # the adapter passes Python ints
        self.t += 1
        rewards = {a: float(actions[a]) for a in self.agents}
        done = any(actions.values())
        obs = self._obs()
        terms = {a: done and self.ending == "flags" for a in self.agents}
        truncs = dict.fromkeys(self.agents, False)
        if done:
            self.agents = []
        return obs, rewards, terms, truncs, {a: {} for a in rewards}


def test_adapter_scores_terminations_by_episode_returns() -> None:
    game = PettingZooGame(Duel, num_envs=3, name="duel")
    assert game.symmetric is True and game.max_steps == 0
    assert game.observation_spaces[0].shape == (4,)  # (2, 2) observations are flattened
    obs0, _ = game.reset(seed=0)
    np.testing.assert_array_equal(obs0, np.zeros((3, 4)))
    result = game.step(np.array([0, 1, 1]), np.array([0, 0, 1]))
    np.testing.assert_array_equal(result.terminated, [False, True, True])
    assert not result.truncated.any()
    np.testing.assert_array_equal(result.outcome, [ONGOING, WIN_0, TIE])
    np.testing.assert_array_equal(result.final_obs[0][:, 0], [1.0, 1.0, 1.0])
    np.testing.assert_array_equal(result.obs[0][:, 0], [1.0, 0.0, 0.0])  # 1 and 2 were reset
    result = game.step(np.array([0, 0, 0]), np.array([1, 0, 0]))
    np.testing.assert_array_equal(result.outcome, [WIN_1, ONGOING, ONGOING])
    assert game.describe()["id"] == "duel"


def test_adapter_treats_vanished_agents_as_the_end() -> None:
    game = PettingZooGame(lambda: Duel(ending="vanish"), num_envs=2)
    game.reset(seed=0)
    result = game.step(np.array([1, 0]), np.array([0, 0]))
    np.testing.assert_array_equal(result.terminated, [True, False])
    np.testing.assert_array_equal(result.outcome, [WIN_0, ONGOING])


def test_adapter_rejects_unsupported_spaces() -> None:
    with pytest.raises(GameError, match="only Box, Discrete and MultiDiscrete observation"):
        PettingZooGame(lambda: Duel(obs_space=spaces.Text(5)), num_envs=1)


class Counter(Duel):
    """Duel whose agents observe the step count as a Discrete (or MultiDiscrete) value."""

    def __init__(self, obs_space: spaces.Space, value=None) -> None:
        super().__init__(obs_space=obs_space)
        self.value = value

    def _obs(self) -> dict[str, np.ndarray]:
        space = self._obs_space
        if self.value is not None:
            return dict.fromkeys(self.agents, self.value)
        if isinstance(space, spaces.Discrete):
            return {a: int(space.start) + self.t % int(space.n) for a in self.agents}
        return {a: np.array([self.t % 3, 1]) for a in self.agents}


def test_discrete_observations_are_one_hot_encoded() -> None:
    game = PettingZooGame(lambda: Counter(spaces.Discrete(4, start=-1)), num_envs=2)
    assert game.observation_spaces[0] == spaces.Box(0.0, 1.0, (4,), np.float32)
    obs0, _ = game.reset(seed=0)
    np.testing.assert_array_equal(obs0, [[1, 0, 0, 0], [1, 0, 0, 0]])  # value -1: the first
    result = game.step(np.array([0, 0]), np.array([0, 0]))
    np.testing.assert_array_equal(result.obs[1], [[0, 1, 0, 0], [0, 1, 0, 0]])
    multi = PettingZooGame(lambda: Counter(spaces.MultiDiscrete([3, 2])), num_envs=1)
    assert multi.observation_spaces[0].shape == (5,)
    obs0, _ = multi.reset(seed=0)
    np.testing.assert_array_equal(obs0, [[1, 0, 0, 0, 1]])  # [0, 1]: category 0, then 1
    result = multi.step(np.array([0]), np.array([0]))
    np.testing.assert_array_equal(result.obs[0], [[0, 1, 0, 0, 1]])


@pytest.mark.parametrize("value", [7, -2, 1.5, "a"])
def test_a_discrete_observation_outside_its_space_is_refused(value) -> None:
    game = PettingZooGame(lambda: Counter(spaces.Discrete(4), value=value), num_envs=1)
    with pytest.raises(GameError, match="observation"):
        game.reset(seed=0)


def test_rock_paper_scissors_trains_and_is_attacked_from_the_command_line(cli, tmp_path) -> None:
    pytest.importorskip("pettingzoo.classic")
    game = '{id: "pettingzoo.classic.rps_v2:parallel_env", trust: true}'
    out = tmp_path / "sp"
    result = cli("selfplay", "--game", game, "--timesteps", "2048", "--rounds", "1",
                 "--trust", "--out", out)  # fmt: skip
    assert result.code == 0, result.err
    agent = out / "agent.safetensors"
    assert agent.is_file()
    spec = tmp_path / "attack.yaml"
    spec.write_text(
        "victim: {game: {id: 'pettingzoo.classic.rps_v2:parallel_env', trust: true}, "
        f"seat: 0, policy: {agent}}}\n"
        "attacks: [{method: baseline, timesteps: 2048, seeds: 1, eval_every: 100000, "
        "eval_episodes: 10, ppo: {num_envs: 8, num_steps: 64}}]\n"
        "defense: null\nevaluation: {episodes: 20, heldout_regulars: [random]}\n"
    )
    result = cli("attack", spec, "--out", tmp_path / "attack", "--trust", "--json")
    assert result.code == 0, result.err
    attack = result.json()  # one attack: its result object
    assert attack["method"] == "baseline" and len(attack["per_seed"]) == 1
    assert 0.0 <= attack["per_seed"][0]["final"]["win_rate"] <= 1.0


def test_an_aec_env_that_is_not_parallelizable_is_a_turn_based_game() -> None:
    from robustrl.games.pettingzoo_turns import PettingZooTurnGame

    class Turns(AECEnv):
        metadata = {"name": "turns"}  # noqa: RUF012 - PettingZoo's API
        possible_agents = ["a", "b"]  # noqa: RUF012 - PettingZoo's API

    # The parallel adapter itself still needs the parallel form, and says why it has none.
    with pytest.raises(GameError, match="is_parallelizable"):
        PettingZooGame(Turns, num_envs=1)
    # Built by import path (as make does), such an env is supported: its seats take turns.
    for path in ("pettingzoo.classic.connect_four_v3:env", "pettingzoo.classic.tictactoe_v3:env"):
        game = PettingZooGame.from_import_path(path, num_envs=2)
        assert isinstance(game, PettingZooTurnGame) and game.turn_based
        game.close()
        game = games.make({"id": path, "trust": True}, num_envs=2, seed=0)
        assert isinstance(game, PettingZooTurnGame)
        assert game.to_act()[0].all()
        game.close()


def test_adapter_rejects_bad_seeds_and_steps_before_reset() -> None:
    game = PettingZooGame(Duel, num_envs=2)
    with pytest.raises(GameError, match="before reset"):
        game.step(np.zeros(2, dtype=np.int64), np.zeros(2, dtype=np.int64))
    with pytest.raises(GameError, match="seed"):
        game.reset(seed=-1)


def test_per_seat_slices_for_seats_that_observe_different_vectors() -> None:
    pytest.importorskip("mpe2")
    spec = {
        "id": "mpe2.simple_push_v3:parallel_env",
        "trust": True,
        "kwargs": {"continuous_actions": True},
        "obs_slices": [{"opponent": [6, 8]}, {"opponent": [17, 19]}],
    }
    game = games.make(spec, num_envs=2, seed=0)
    assert np.flatnonzero(game.layouts[0].mask("opponent")).tolist() == [6, 7]
    assert np.flatnonzero(game.layouts[1].mask("opponent")).tolist() == [17, 18]
    game.close()
    from pydantic import ValidationError

    from robustrl.specs import GameSpec

    with pytest.raises(ValidationError, match="one mapping per seat"):
        GameSpec.model_validate({**spec, "obs_slices": [{"opponent": [6, 8]}] * 3})
    with pytest.raises(GameError, match="seat 0"):  # one mapping for both seats does not fit
        games.make({**spec, "obs_slices": {"opponent": [17, 19]}}, num_envs=1)


@pytest.mark.parametrize(
    "spec",
    [
        {"id": PUSH_AEC, "kwargs": CONTINUOUS},
        {"id": PUSH, "obs_slices": [{"opponent": [6, 8]}, {"opponent": [17, 19]}]},
    ],
    ids=["aec-continuous", "parallel-discrete-slices"],
)
def test_adapter_passes_check_game(spec: dict[str, Any]) -> None:
    from robustrl.games.testing import check_game

    check_game(games.make({**spec, "trust": True}, num_envs=3, seed=0), seed=2)


def test_countdown_game_passes_check_game() -> None:
    # The small Game the view tests are built on is itself a conforming Game.
    from robustrl.games.testing import check_game

    check_game(CountdownGame(num_envs=4))
