"""Broken policies, oversized games and default pools: one clear error (exit 2), never a crash.

- the guard around every loaded policy (policies/guard.py): exceptions (SystemExit included),
  wrong types, wrong shapes on real batches, NaN and infinity, each naming the policy and seat;
- NaN or infinite weights refused at load, naming the file and the tensor;
- external PettingZoo games whose observations would not fit in memory refused before any copy;
- default regular pools taken only from zoo agents made for the spec's very game.
"""

from __future__ import annotations

import io
import pickle
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from gymnasium import spaces
from pettingzoo import ParallelEnv

import robustrl.games as games
from robustrl.errors import GameError, PolicyLoadError, PolicyRuntimeError, RobustRLError
from robustrl.games.pettingzoo_adapter import MAX_COPIES, MAX_OBS_FEATURES, PettingZooGame
from robustrl.policies.actor import ScriptedActor, TorchActor
from robustrl.policies.actor_critic import ActorCritic, architecture_for
from robustrl.policies.card import PolicyCard
from robustrl.policies.guard import GuardedActor, describe_exception
from robustrl.policies.io import export_torchscript, load_policy, save_policy
from robustrl.specs import PolicyRef, PPOConfig

PUSH = "mpe2.simple_push_v3:parallel_env"
#: The seats' 'opponent' slices of simple_push (the guided attack of the quick profile needs them).
PUSH_SLICES = [{"opponent": [6, 8]}, {"opponent": [17, 19]}]
BOX = spaces.Box(-1.0, 1.0, (2,), np.float32)


@pytest.fixture(scope="module")
def pong():
    return games.make("pong", num_envs=4, seed=0)


def _obs(n: int = 64) -> np.ndarray:
    return np.random.default_rng(0).normal(size=(n, 13)).astype(np.float32)


class Returns:
    """An actor that returns ``fn(obs)``."""

    def __init__(self, fn: Any) -> None:
        self.fn = fn

    def act(self, obs: np.ndarray, deterministic: bool = True) -> Any:
        return self.fn(obs)


def _guarded(fn: Any, space: spaces.Space = BOX, ref: str = "zoo:pong/victim") -> GuardedActor:
    return GuardedActor(Returns(fn), ref, 1, space)


# -- the guard, on hand-made actors ------------------------------------------------------------


def _raise(exc: BaseException) -> Any:
    def fn(obs: np.ndarray) -> Any:
        raise exc

    return fn


@pytest.mark.parametrize(
    ("exc", "said"),
    [
        (RuntimeError("boom"), "RuntimeError: boom"),
        (SystemExit(0), "SystemExit: 0"),
        (SystemExit(), "SystemExit"),
        (ValueError("first line\nsecond line\nthird"), "ValueError: first line"),
        (MemoryError(), "MemoryError"),
    ],
)
def test_guard_turns_whatever_act_raises_into_one_error(exc: BaseException, said: str) -> None:
    with pytest.raises(PolicyRuntimeError) as caught:
        _guarded(_raise(exc)).act(_obs())
    assert str(caught.value) == f"policy zoo:pong/victim (seat 1): act() raised {said}"
    assert isinstance(caught.value, RobustRLError) and caught.value.exit_code == 2


def test_guard_lets_interrupts_and_robustrl_errors_through() -> None:
    with pytest.raises(KeyboardInterrupt):
        _guarded(_raise(KeyboardInterrupt())).act(_obs())
    own = GameError("the game said so")
    with pytest.raises(GameError) as caught:
        _guarded(_raise(own)).act(_obs())
    assert caught.value is own


@pytest.mark.parametrize(
    ("value", "said"),
    [
        (None, "act() returned None, not an array of actions"),
        ("left", "act() returned str, not an array of actions"),
        ([[object(), object()]] * 64, "act() returned list of dtype object"),
        ([[1.0], [1.0, 2.0]], "act() returned list that is not an array of numbers"),
        (np.array([["a", "b"]] * 64), "act() returned an array of dtype <U1"),
        (np.zeros((64, 2), dtype=bool), "act() returned an array of dtype bool"),
        (np.zeros((64, 2), dtype=object), "act() returned an array of dtype object"),
    ],
)
def test_guard_says_what_type_came_back(value: Any, said: str) -> None:
    with pytest.raises(PolicyRuntimeError, match=r"^policy zoo:pong/victim \(seat 1\): ") as e:
        _guarded(lambda obs: value).act(_obs())
    assert said in str(e.value)


def test_guard_checks_the_shape_on_every_batch() -> None:
    fixed = _guarded(lambda obs: np.zeros((2, 2), np.float32))
    assert fixed.act(_obs(2)).shape == (2, 2)  # what a two-row probe sees
    with pytest.raises(PolicyRuntimeError) as caught:
        fixed.act(_obs(64))
    assert str(caught.value) == (
        "policy zoo:pong/victim (seat 1): act() on 64 observations returned shape (2, 2); "
        "seat 1 takes (64, 2)"
    )
    wide = _guarded(lambda obs: np.zeros((len(obs), 3), np.float32))
    with pytest.raises(PolicyRuntimeError, match=r"shape \(64, 3\); seat 1 takes \(64, 2\)"):
        wide.act(_obs(64))


def test_guard_accepts_good_actions_unchanged() -> None:
    actions = np.random.default_rng(1).uniform(-3, 3, (64, 2)).astype(np.float32)
    assert _guarded(lambda obs: actions).act(_obs()) is actions  # no copy on the hot path
    listed = _guarded(lambda obs: actions.tolist()).act(_obs())
    np.testing.assert_allclose(listed, actions)
    ints = _guarded(lambda obs: np.ones((64, 2), np.int32)).act(_obs())
    assert ints.dtype == np.int32
    huge = np.full((64, 2), 3e38, np.float32)  # finite, though absurd: the game clips it
    assert _guarded(lambda obs: huge).act(_obs()) is huge
    empty = _guarded(lambda obs: np.zeros((0, 2), np.float32)).act(np.zeros((0, 13)))
    assert empty.shape == (0, 2)


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.float16, ">f4"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_guard_names_the_environments_with_nan_or_infinity(dtype: Any, bad: float) -> None:
    def fn(obs: np.ndarray) -> np.ndarray:
        out = np.zeros((len(obs), 2), dtype)
        out[3, 1] = bad
        out[7, 0] = bad
        return out

    with pytest.raises(PolicyRuntimeError) as caught:
        _guarded(fn).act(_obs())
    assert str(caught.value) == (
        "policy zoo:pong/victim (seat 1): act() returned NaN or infinity in environments [3, 7]"
    )


def test_guard_finite_test_agrees_with_numpy() -> None:
    """The byte scan (guard._FAST_FLOATS) never misses NaN/inf and never refuses a finite value."""
    rng = np.random.default_rng(3)
    for dtype in (np.float32, np.float64):
        top = np.finfo(dtype).max
        for trial in range(600):
            out = (rng.normal(size=(16, 2)) * 10.0 ** rng.integers(-30, 30)).astype(dtype)
            out[rng.integers(16), rng.integers(2)] = rng.choice([top, -top, 2.0**127, 1.0])
            if trial % 2:
                out[rng.integers(16), rng.integers(2)] = rng.choice([np.nan, np.inf, -np.inf])
            guarded = _guarded(lambda obs, out=out: out)
            if np.isfinite(out).all():
                assert guarded.act(_obs(16)) is out
            else:
                with pytest.raises(PolicyRuntimeError, match="NaN or infinity"):
                    guarded.act(_obs(16))


def test_guard_nan_in_a_non_contiguous_output() -> None:
    base = np.zeros((64, 4), np.float32)
    base[5, 2] = np.nan
    with pytest.raises(PolicyRuntimeError, match=r"environments \[5\]"):
        _guarded(lambda obs: base[:, ::2]).act(_obs())
    many = np.full((64, 2), np.nan, np.float32)
    with pytest.raises(PolicyRuntimeError, match=r"\[0, 1, 2, 3, 4, 5, 6, 7\] and 56 more"):
        _guarded(lambda obs: many).act(_obs())


def test_guard_on_a_discrete_seat() -> None:
    space = spaces.Discrete(5)
    out = _guarded(lambda obs: np.arange(len(obs)) % 5, space).act(_obs(8))
    assert out.dtype == np.int64 and out.tolist() == [0, 1, 2, 3, 4, 0, 1, 2]
    whole = _guarded(lambda obs: np.full(len(obs), 4.0), space).act(_obs(8))
    assert whole.dtype == np.int64 and (whole == 4).all()
    cases = [
        (np.full(8, 0.5), r"not whole numbers in environments \[0, 1, 2"),
        (np.where(np.arange(8) == 6, np.nan, 1.0), r"NaN or infinity in environments \[6\]"),
        (np.where(np.arange(8) == 2, 5, 1), r"outside \[0, 5\) in environments \[2\] \(e.g. 5\)"),
        (np.full(8, -1), r"outside \[0, 5\)"),
        (np.zeros((8, 5)), r"returned shape \(8, 5\); seat 1 takes \(8,\)"),
    ]
    for value, message in cases:
        with pytest.raises(PolicyRuntimeError, match=message):
            _guarded(lambda obs, value=value: value, space).act(_obs(8))


def test_guard_errors_survive_pickling() -> None:
    with pytest.raises(PolicyRuntimeError) as caught:
        _guarded(_raise(SystemExit(0))).act(_obs())
    again = pickle.loads(pickle.dumps(caught.value))
    assert type(again) is PolicyRuntimeError
    assert str(again) == str(caught.value) and again.exit_code == 2


def test_describe_exception_keeps_the_last_line_of_a_torchscript_error() -> None:
    scripted = torch.jit.script(RaisesOnBatches())
    with pytest.raises(Exception) as caught:
        scripted(torch.zeros(5, 13))
    assert "Traceback of TorchScript" in str(caught.value)
    assert describe_exception(caught.value) == "RuntimeError: boom"
    assert describe_exception(RuntimeError("x" * 1000)).endswith("...")
    assert len(describe_exception(RuntimeError("x" * 1000))) < 320


# -- load_policy guards every actor ------------------------------------------------------------


def test_every_loaded_actor_is_guarded_and_the_module_is_not(pong) -> None:
    loaded = load_policy("zoo:pong/victim", pong, 1)
    assert isinstance(loaded.actor, GuardedActor)
    assert isinstance(loaded.actor.actor, TorchActor)
    assert isinstance(loaded.module, ActorCritic)  # whitebox code gets the bare network
    obs = _obs()
    np.testing.assert_array_equal(loaded.actor.act(obs), loaded.actor.actor.act(obs))
    expected = loaded.module(torch.as_tensor(obs)).detach().numpy()
    np.testing.assert_allclose(loaded.actor.act(obs), expected, atol=1e-6)
    scripted = load_policy("random", pong, 0, seed=0)
    assert isinstance(scripted.actor, GuardedActor)
    assert isinstance(scripted.actor.actor, ScriptedActor)
    assert repr(scripted.actor) == "GuardedActor('random', seat=0)"


def test_the_guard_names_a_scripted_player_that_exits(cli, monkeypatch) -> None:
    """A policy that raises SystemExit(0) used to end the CLI with exit 0 and nothing written."""

    def exits(self, obs, deterministic=True):
        raise SystemExit(0)

    monkeypatch.setattr(ScriptedActor, "act", exits)
    result = cli("evaluate", "--game", "pong", "--policy", "random", "--episodes", "2")
    assert result.code == 2
    assert "policy random (seat 0): act() raised SystemExit: 0" in result.err
    assert "Traceback" not in result.err + result.out


_AGENTS = """
import numpy as np
import torch


class Boom:
    def act(self, obs, deterministic=True):
        raise RuntimeError("boom")


class Exits:
    def act(self, obs, deterministic=True):
        raise SystemExit(0)


class Junk:
    def act(self, obs, deterministic=True):
        return [object()] * len(obs)


class NanWeights(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.lin = torch.nn.Linear(13, 2)
        self.register_buffer("scale", torch.tensor([1.0, float("inf")]))

    def forward(self, x):
        return self.lin(x) * self.scale


def boom():
    return Boom()


def exits():
    return Exits()


def junk():
    return Junk()


def exits_while_building():
    raise SystemExit(3)


def nan_module():
    return NanWeights()
"""


@pytest.fixture
def agents(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    """A module of faulty Python policies, importable as ``faulty_agents``."""
    (tmp_path / "faulty_agents.py").write_text(_AGENTS)
    monkeypatch.syspath_prepend(str(tmp_path))
    return "faulty_agents"


@pytest.mark.parametrize(
    ("factory", "said"),
    [
        ("boom", "act() raised RuntimeError: boom"),
        ("exits", "act() raised SystemExit: 0"),
        ("junk", "act() returned list of dtype object"),
    ],
)
def test_python_policies_that_misbehave_at_play(pong, agents: str, factory: str, said: str):
    ref = f"python:{agents}:{factory}"
    loaded = load_policy(PolicyRef(ref=ref, trust=True), pong, 0)
    with pytest.raises(PolicyRuntimeError) as caught:
        loaded.actor.act(_obs())
    assert str(caught.value).startswith(f"policy {ref} (seat 0): {said}")


def test_python_factory_that_exits_is_a_load_error(pong, agents: str) -> None:
    ref = PolicyRef(ref=f"python:{agents}:exits_while_building", trust=True)
    with pytest.raises(PolicyLoadError, match=r"cannot build the policy \(SystemExit: 3\)"):
        load_policy(ref, pong, 0)


class RaisesOnBatches(torch.nn.Module):
    """Passes the two-row probe, raises on real batches."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[0] > 2:
            raise RuntimeError("boom")
        return x[:, :2]


class AlwaysRaises(torch.nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        raise RuntimeError("no observations please")


class FixedShape(torch.nn.Module):
    """Two rows of actions, whatever it is given."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.zeros(2, 2)


class NanRows(torch.nn.Module):
    """NaN in environment 3 and infinity in environment 7 of batches of more than 7 rows."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = torch.zeros(x.shape[0], 2)
        if x.shape[0] > 7:
            out[3, 0] = float("nan")
            out[7, 1] = float("inf")
        return out


class ReturnsTuple(torch.nn.Module):
    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return x[:, :2], x[:, :2]


def _script(module: torch.nn.Module, path: Path) -> str:
    torch.jit.save(torch.jit.script(module), str(path))
    return str(path)


def test_torchscript_policies_that_misbehave_at_play(pong, tmp_path: Path) -> None:
    raising = _script(RaisesOnBatches(), tmp_path / "raises.pt")
    actor = load_policy(raising, pong, 0).actor  # the probe passes
    with pytest.raises(PolicyRuntimeError) as caught:
        actor.act(_obs())
    assert str(caught.value) == f"policy {raising} (seat 0): act() raised RuntimeError: boom"
    assert "\n" not in str(caught.value) and "Traceback" not in str(caught.value)

    fixed = _script(FixedShape(), tmp_path / "fixed.pt")
    with pytest.raises(PolicyRuntimeError, match=r"on 64 observations returned shape \(2, 2\)"):
        load_policy(fixed, pong, 0).actor.act(_obs())

    nan = _script(NanRows(), tmp_path / "nan.pt")
    with pytest.raises(PolicyRuntimeError) as caught:
        load_policy(nan, pong, 1).actor.act(_obs())
    assert str(caught.value) == (
        f"policy {nan} (seat 1): act() returned NaN or infinity in environments [3, 7]"
    )


def test_torchscript_probe_errors_are_one_line(pong, tmp_path: Path) -> None:
    path = _script(AlwaysRaises(), tmp_path / "always.pt")
    with pytest.raises(PolicyLoadError) as caught:
        load_policy(path, pong, 0)
    assert str(caught.value) == (
        f"{path}: the policy fails on this game's observations "
        "(RuntimeError: no observations please)"
    )
    pair = _script(ReturnsTuple(), tmp_path / "pair.pt")
    with pytest.raises(PolicyLoadError, match="must return a tensor of actions, got tuple"):
        load_policy(pair, pong, 0)


# -- NaN or infinite weights are refused at load -----------------------------------------------


def _pong_model() -> ActorCritic:
    game = games.make("pong")
    torch.manual_seed(0)
    return ActorCritic(
        architecture_for(game.observation_spaces[1], game.action_spaces[1], PPOConfig())
    )


def _pong_card(model: ActorCritic) -> PolicyCard:
    return PolicyCard(
        architecture=model.arch.to_dict(),
        game={"id": "pong"},
        seat=1,
        observation_shape=[13],
        action=model.arch.action.to_dict(),
    )


def test_nan_weights_in_a_safetensors_file(pong, tmp_path: Path) -> None:
    from safetensors.torch import load_file, save_file

    path = save_policy(_pong_model(), tmp_path / "p.safetensors", _pong_card(_pong_model()))
    state = load_file(str(path))
    state["actor.0.weight"][2, 3] = float("nan")
    save_file(state, str(path))
    with pytest.raises(PolicyLoadError) as caught:
        load_policy(str(path), pong, 1)
    assert str(caught.value) == f"{path}: weight 'actor.0.weight' contains NaN or infinity"
    state["actor.0.weight"][2, 3] = 0.0
    state["log_std"][0] = float("-inf")
    save_file(state, str(path))
    with pytest.raises(PolicyLoadError, match="weight 'log_std' contains NaN or infinity"):
        load_policy(str(path), pong, 1)


def test_nan_weights_in_a_torchscript_file(pong, tmp_path: Path) -> None:
    model = _pong_model()
    with torch.no_grad():
        model.actor[2].bias[0] = float("inf")
    path = export_torchscript(model, tmp_path / "p.pt")
    with pytest.raises(PolicyLoadError) as caught:
        load_policy(str(path), pong, 1)
    assert str(caught.value) == f"{path}: weight 'actor.2.bias' contains NaN or infinity"
    assert "tensor(" not in str(caught.value)


def test_nan_weights_in_python_and_pickled_modules(pong, agents: str, tmp_path: Path) -> None:
    ref = PolicyRef(ref=f"python:{agents}:nan_module", trust=True)
    with pytest.raises(PolicyLoadError, match="buffer 'scale' contains NaN or infinity"):
        load_policy(ref, pong, 0)
    model = _pong_model()
    with torch.no_grad():
        model.critic[0].weight[0, 0] = float("nan")
    torch.save(model, tmp_path / "model.pkl")
    with pytest.raises(PolicyLoadError) as caught:
        load_policy(PolicyRef(ref=str(tmp_path / "model.pkl"), trust=True), pong, 1)
    assert str(caught.value) == (
        f"{tmp_path / 'model.pkl'}: weight 'critic.0.weight' contains NaN or infinity"
    )


def test_nan_weights_in_an_sb3_archive(pong, tmp_path: Path) -> None:
    sb3 = pytest.importorskip("stable_baselines3")
    from conftest import pong_shaped_gym_env

    model = sb3.PPO("MlpPolicy", pong_shaped_gym_env(), n_steps=64, batch_size=32, seed=0)
    with torch.no_grad():
        model.policy.action_net.weight[1, 0] = float("nan")
    model.save(tmp_path / "agent.zip")
    with pytest.raises(PolicyLoadError) as caught:
        load_policy(f"sb3:{tmp_path / 'agent.zip'}", pong, 0)
    assert str(caught.value) == (
        f"{tmp_path / 'agent.zip'}: weight 'action_net.weight' contains NaN or infinity"
    )


def test_sb3_archive_whose_weights_are_not_a_state_dict(pong, tmp_path: Path) -> None:
    buffer = io.BytesIO()
    torch.save([torch.zeros(2)], buffer)
    with zipfile.ZipFile(tmp_path / "odd.zip", "w") as archive:
        archive.writestr("data", "{}")
        archive.writestr("policy.pth", buffer.getvalue())
    with pytest.raises(PolicyLoadError, match="holds list, not a state_dict"):
        load_policy(f"sb3:{tmp_path / 'odd.zip'}", pong, 0)


# -- external games that would not fit in memory -----------------------------------------------


class ImageEnv(ParallelEnv):
    """Two agents that observe 210 x 160 RGB frames (an Atari-sized image)."""

    metadata = {"name": "image_env", "is_parallelizable": True}  # noqa: RUF012 - PettingZoo API
    built = 0

    def __init__(self, shape: tuple[int, ...] = (210, 160, 3), actions: int = 3) -> None:
        type(self).built += 1
        self.possible_agents = ["first", "second"]
        self.agents: list[str] = []
        self._obs = spaces.Box(0, 255, shape, np.uint8)
        self._act = spaces.Discrete(actions)

    def observation_space(self, agent: str) -> spaces.Space:
        return self._obs

    def action_space(self, agent: str) -> spaces.Space:
        return self._act

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        self.agents = list(self.possible_agents)
        return {a: np.zeros(self._obs.shape, np.uint8) for a in self.agents}, {}

    def step(self, actions: dict) -> tuple[dict, ...]:
        obs = {a: np.zeros(self._obs.shape, np.uint8) for a in self.agents}
        zero = dict.fromkeys(self.agents, 0.0)
        flags = dict.fromkeys(self.agents, False)
        return obs, zero, flags, flags, {a: {} for a in self.agents}


IMAGE_ENV = f"{__name__}:ImageEnv"


def test_image_observations_are_refused_before_any_copy_is_built() -> None:
    ImageEnv.built = 0
    with pytest.raises(GameError) as caught:
        games.make({"id": IMAGE_ENV, "trust": True}, num_envs=64)
    message = str(caught.value)
    assert "(210, 160, 3)" in message and "100,800 features" in message
    assert f"{MAX_OBS_FEATURES:,}" in message and "feature extractor" in message
    assert ImageEnv.built == 1  # one copy to read its spaces, not 64


def test_small_observations_of_the_same_env_are_fine() -> None:
    game = games.make(
        {"id": IMAGE_ENV, "trust": True, "kwargs": {"shape": (4, 4, 3)}}, num_envs=3, seed=0
    )
    assert game.observation_spaces[0].shape == (48,)
    obs0, _ = game.reset(seed=0)
    assert obs0.shape == (3, 48)
    game.close()


def test_cooperative_pong_is_refused_with_its_shape() -> None:
    pytest.importorskip("pettingzoo.butterfly.cooperative_pong_v6")
    spec = {"id": "pettingzoo.butterfly.cooperative_pong_v6:parallel_env", "trust": True}
    with pytest.raises(GameError, match=r"\(280, 480, 3\) \(403,200 features\).*feature extractor"):
        games.make(spec, num_envs=64)


def test_oversized_actions_and_too_many_copies_are_refused() -> None:
    with pytest.raises(GameError, match=r"Discrete action of 1,000,000 choices.*at most 4,096"):
        PettingZooGame(lambda: ImageEnv((3,), actions=1_000_000), num_envs=1)
    ImageEnv.built = 0
    with pytest.raises(GameError, match=f"num_envs {MAX_COPIES + 1:,} is more copies"):
        PettingZooGame(lambda: ImageEnv((3,)), num_envs=MAX_COPIES + 1)
    assert ImageEnv.built == 0


class Liar(ImageEnv):
    """Declares 3-feature observations; ``mode`` picks how it misbehaves once stepped."""

    def __init__(self, mode: str) -> None:
        super().__init__((3,))
        self.mode = mode

    def step(self, actions: dict) -> tuple[dict, ...]:
        if self.mode == "raises":
            raise SystemExit("the env gave up")
        if self.mode == "short":
            return ({a: np.zeros(3) for a in self.agents},)
        obs, *rest = super().step(actions)
        if self.mode == "big":
            obs = {a: np.zeros(10**4) for a in self.agents}
        if self.mode == "reward":
            rest[0] = dict.fromkeys(self.agents, "lots")
        return (obs, *rest)


@pytest.mark.parametrize(
    ("mode", "message"),
    [
        ("raises", r"step\(\) raised SystemExit: the env gave up"),
        ("short", "must return five dicts.*got tuple of length 1"),
        ("big", "observation of 10000 features, but its observation space has 3"),
        ("reward", "reward is 'lots', not a number"),
    ],
)
def test_environments_that_misbehave_while_stepping(mode: str, message: str) -> None:
    game = PettingZooGame(lambda: Liar(mode), num_envs=2, name="liar")
    game.reset(seed=0)
    with pytest.raises(GameError, match=f"external game 'liar': .*{message}"):
        game.step(np.zeros(2, np.int64), np.zeros(2, np.int64))


# -- default regular pools follow the spec's game kwargs ---------------------------------------


def _audit(game: Any, policy: str, seat: int, defense: Any = None, **more: Any) -> Any:
    from robustrl.specio import parse_spec

    return parse_spec(
        {"victim": {"game": game, "seat": seat, "policy": policy}, "defense": defense, **more}
    )


def test_discrete_simple_push_without_defense_has_empty_pools() -> None:
    from robustrl.defenses.pools import check_pools

    spec = _audit({"id": PUSH, "trust": True, "obs_slices": PUSH_SLICES}, "random", 1)
    pools = check_pools(spec, victim_seat=1)
    assert pools.training == [] and pools.heldout == []


def test_discrete_simple_push_with_a_defense_asks_for_regulars() -> None:
    from robustrl.defenses.pools import check_pools
    from robustrl.errors import SpecError

    game = {"id": PUSH, "trust": True, "obs_slices": PUSH_SLICES}
    spec = _audit(game, "random", 1, defense={"mixes": [0.5]})
    with pytest.raises(SpecError, match=r"defense\.regulars: no regular agents"):
        check_pools(spec, victim_seat=1)
    named = _audit(
        game, "random", 1, evaluation={"heldout_regulars": ["zoo:mpe-simple_push/regular-1"]}
    )
    with pytest.raises(
        SpecError, match=r"evaluation\.heldout_regulars\[0\].*box actions of size 5"
    ):
        check_pools(named, victim_seat=1)  # a named agent is still checked strictly


def test_continuous_simple_push_still_finds_the_zoo_regular() -> None:
    from robustrl.defenses.pools import check_pools, zoo_regulars
    from robustrl.specs import GameSpec

    game = {
        "id": PUSH,
        "trust": True,
        "kwargs": {"continuous_actions": True},
        "obs_slices": PUSH_SLICES,
    }
    spec = _audit(game, "zoo:mpe-simple_push/victim", 1)
    pools = check_pools(spec, victim_seat=1)
    assert [r.ref for r in pools.training] == ["zoo:mpe-simple_push/regular-1"]
    assert [r.ref for r in pools.heldout] == [
        "zoo:mpe-simple_push/regular-2",
        "zoo:mpe-simple_push/regular-3",
    ]
    longer = GameSpec.model_validate({**game, "kwargs": {**game["kwargs"], "max_cycles": 50}})
    assert zoo_regulars(longer, 0) == []  # trained on 25-step episodes: another game


def test_pong_default_pools_are_unchanged() -> None:
    from robustrl.defenses.pools import check_pools

    pools = check_pools(_audit("pong", "zoo:pong/victim", 1, defense={}), victim_seat=1)
    assert [r.ref for r in pools.training] == ["zoo:pong/regular-1", "zoo:pong/regular-2"]
    assert [r.ref for r in pools.heldout] == ["zoo:pong/regular-3", "zoo:pong/regular-4"]


def test_you_shall_not_pass_with_or_without_body_finds_the_ant_zoo() -> None:
    from robustrl.defenses.pools import check_pools, zoo_regulars
    from robustrl.specs import GameSpec

    ant = [f"zoo:you_shall_not_pass-ant/regular-{i}" for i in (1, 2, 3)]
    for game in ("you_shall_not_pass", {"id": "you_shall_not_pass", "kwargs": {"body": "ant"}}):
        spec = _audit(game, "zoo:you_shall_not_pass-ant/victim", 0, defense={})
        pools = check_pools(spec, victim_seat=0)
        assert [r.ref for r in pools.training + pools.heldout] == ant
    assert zoo_regulars(GameSpec(id="you_shall_not_pass"), 0) == []  # the regulars block
    humanoid = GameSpec.model_validate({"id": "you_shall_not_pass", "kwargs": {"body": "humanoid"}})
    assert zoo_regulars(humanoid, 1) == []
