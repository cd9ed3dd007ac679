"""Any external two-player PettingZoo environment as a batched robustrl :class:`Game`.

``PettingZooGame.from_import_path("mpe2.simple_push_v3:parallel_env", num_envs=8)`` holds eight
copies of the environment and steps them one after another (a Python loop: an adapter trades speed
for generality; the built-in games are vectorized). Parallel and parallelizable AEC environments
are accepted (AEC ones are converted with ``aec_to_parallel``); an AEC environment that is not
marked ``is_parallelizable`` (connect four, tic-tac-toe, go, chess: the players take turns) is
built by :func:`pettingzoo_game` as a
:class:`~robustrl.games.pettingzoo_turns.PettingZooTurnGame` instead. Actions are Box or
Discrete; observations are Box, or Discrete and MultiDiscrete, handed out one-hot encoded
(rock paper scissors observes the opponent's last move as Discrete(4): four 0/1 features).
Seat 0 and seat 1 are the environment's ``possible_agents`` in order.

An episode ends in a copy as soon as either agent is terminated or truncated, or the environment
removes its agents; the outcome compares the two seats' episode returns (higher wins, equal is a
tie), because an arbitrary PettingZoo environment has no notion of who won.

Sizes are bounded before anything scales with them: a seat's flattened observation may have at
most :data:`MAX_OBS_FEATURES` features (policies here are MLPs over feature vectors; an image
observation needs a feature extractor first), its action at most :data:`MAX_ACTION_SIZE`
dimensions or choices, and one game at most :data:`MAX_COPIES` copies. The first copy is built
and checked before the other ``num_envs - 1``.
"""

from __future__ import annotations

import contextlib
import functools
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils.conversions import aec_to_parallel

from robustrl.errors import GameError
from robustrl.games.base import ONGOING, TIE, WIN_0, WIN_1, Game, ObsLayout, StepResult
from robustrl.imports import resolve

#: Named observation ranges: one mapping for both seats, or one per seat.
Slices = Mapping[str, tuple[int, int]] | Sequence[Mapping[str, tuple[int, int]]] | None

#: Upper bound (exclusive) of the per-episode seeds handed to the wrapped environments.
_SEED_BOUND = 2**31 - 1

#: Most features a seat's flattened observation may have (a 128 x 128 grey image is 16,384).
MAX_OBS_FEATURES = 16_384
#: Most dimensions of a Box action, or choices of a Discrete one, per seat.
MAX_ACTION_SIZE = 4_096
#: Most copies of an external environment one game holds (they are stepped one after another).
MAX_COPIES = 4_096


def _describe(exc: BaseException) -> str:
    """``"ValueError: bad thing"``: the exception's type and the first line of its message."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    message = lines[0][:300] if lines else ""
    return f"{type(exc).__name__}: {message}" if message else type(exc).__name__


def import_factory(path: str) -> Callable[..., Any]:
    """Resolve ``"module:factory"`` (the factory may be dotted: ``"pkg.mod:Class.make"``).

    Raises :class:`GameError` when the path is malformed, the module cannot be imported, the
    attribute does not exist, or it is not callable.
    """
    module_name, sep, attr = path.partition(":")
    if not sep or not module_name or not attr:
        raise GameError(
            f"external game {path!r}: expected an import path 'module:factory', "
            "e.g. 'mpe2.simple_push_v3:parallel_env'"
        )
    try:
        obj = resolve(path)
    except ImportError as exc:
        raise GameError(
            f"external game {path!r}: cannot import module {module_name!r}: {exc}"
        ) from None
    except AttributeError as exc:
        raise GameError(f"external game {path!r}: {exc}") from None
    except Exception as exc:  # a module that fails while importing is still the user's input
        raise GameError(
            f"external game {path!r}: importing module {module_name!r} failed: "
            f"{type(exc).__name__}: {exc}"
        ) from None
    if not callable(obj):
        raise GameError(f"external game {path!r}: {attr!r} is not callable")
    return obj


def as_parallel(env: Any, name: str) -> ParallelEnv:
    """Return ``env`` as a ParallelEnv, converting an AEC env; GameError for anything else."""
    if isinstance(env, ParallelEnv):
        return env
    if isinstance(env, AECEnv):
        try:
            return aec_to_parallel(env)
        except AssertionError:
            # aec_to_parallel asserts the env declares itself parallelizable; say so plainly.
            raise GameError(
                f"external game {name!r}: the AEC environment is not marked "
                "'is_parallelizable' in its metadata, so it cannot be stepped simultaneously"
            ) from None
    raise GameError(
        f"external game {name!r}: the factory returned {type(env).__name__}, "
        "not a PettingZoo ParallelEnv or AECEnv"
    )


def _one_hot_sizes(space: spaces.Space) -> list[int] | None:
    """The category counts of a Discrete (one) or MultiDiscrete (one per entry) observation
    space, whose observations are handed out one-hot encoded; None for other spaces."""
    if isinstance(space, spaces.Discrete):
        return [int(space.n)]
    if isinstance(space, spaces.MultiDiscrete):
        return [int(n) for n in np.asarray(space.nvec).reshape(-1)]
    return None


def _observation_box(space: spaces.Space, name: str, agent: str) -> spaces.Box:
    """The float32 Box of one agent's observations, flattened to one dimension (Discrete and
    MultiDiscrete observations one-hot encoded: one 0/1 feature per category).

    GameError, before anything is allocated, when it has more than MAX_OBS_FEATURES features.
    """
    categories = _one_hot_sizes(space)
    if categories is not None:
        features = sum(categories)
        if features > MAX_OBS_FEATURES:
            raise GameError(
                f"external game {name!r}: agent {agent!r} observes {space}, {features:,} "
                f"features one-hot encoded; robustrl takes at most {MAX_OBS_FEATURES:,} per seat"
            )
        return spaces.Box(0.0, 1.0, (features,), dtype=np.float32)
    if not isinstance(space, spaces.Box):
        raise GameError(
            f"external game {name!r}: agent {agent!r} has observation space {space}; "
            "only Box, Discrete and MultiDiscrete observation spaces are supported"
        )
    features = math.prod(int(d) for d in space.shape)
    if features > MAX_OBS_FEATURES:
        raise GameError(
            f"external game {name!r}: agent {agent!r} observes shape {tuple(space.shape)} "
            f"({features:,} features); robustrl takes at most {MAX_OBS_FEATURES:,} features per "
            "seat. Image observations need a feature extractor: wrap the environment so that it "
            "returns a small feature vector (positions, velocities) instead of pixels"
        )
    # Observations are handed out as flat float32 vectors (the layouts index one axis).
    low = np.asarray(space.low, dtype=np.float32).reshape(-1)
    high = np.asarray(space.high, dtype=np.float32).reshape(-1)
    return spaces.Box(low, high, dtype=np.float32)


def _check_action_space(space: spaces.Space, name: str, agent: str) -> None:
    """GameError unless ``space`` is a Box or Discrete space of at most MAX_ACTION_SIZE."""
    if isinstance(space, spaces.Box):
        size = math.prod(int(d) for d in space.shape)
        what = f"a Box action of shape {tuple(space.shape)} ({size:,} dimensions)"
    elif isinstance(space, spaces.Discrete):
        size = int(space.n)
        what = f"a Discrete action of {size:,} choices"
    else:
        raise GameError(
            f"external game {name!r}: agent {agent!r} has action space {space}; "
            "only Box and Discrete action spaces are supported"
        )
    if size > MAX_ACTION_SIZE:
        raise GameError(
            f"external game {name!r}: agent {agent!r} has {what}; robustrl takes at most "
            f"{MAX_ACTION_SIZE:,} per seat"
        )


def _check_num_envs(num_envs: int, name: str) -> None:
    """GameError for more copies than the adapters hold (Game.__init__ checks the type)."""
    if isinstance(num_envs, (int, np.integer)) and num_envs > MAX_COPIES:
        raise GameError(
            f"external game {name!r}: num_envs {num_envs:,} is more copies than the "
            f"adapter holds (at most {MAX_COPIES:,}; they are stepped one after another)"
        )


def _build_env(factory: Callable[[], Any], name: str) -> Any:
    """One copy of the environment, as the factory returns it; GameError when it fails."""
    try:
        return factory()
    except (KeyboardInterrupt, GameError):
        raise
    except BaseException as exc:  # bad env_kwargs and the like (SystemExit too): user input
        raise GameError(
            f"external game {name!r}: building the environment failed: {_describe(exc)}"
        ) from None


def build_copies(
    game: Any,
    factory: Callable[[], Any],
    first: Any,
    convert: Callable[[Any, str], Any],
    obs_slices: Slices,
    name: str,
) -> None:
    """Fill ``game._envs`` with ``game.num_envs`` copies, each passed through ``convert``.

    The first copy (``first``, when the caller already built it to pick the adapter) is checked
    by ``game._setup`` before the other ``num_envs - 1`` are built; on any failure every copy
    built so far is closed.
    """
    try:
        env = first if first is not None else _build_env(factory, name)
        game._envs.append(convert(env, name))
        game._setup(obs_slices, name)
        for _ in range(1, game.num_envs):
            game._envs.append(convert(_build_env(factory, name), name))
    except BaseException:
        game.close()
        raise


def _two_agents(env: Any, name: str) -> tuple[Any, Any]:
    """The env's ``possible_agents``, which must be exactly two (seat 0, seat 1)."""
    agents = list(getattr(env, "possible_agents", None) or [])
    if len(agents) != 2:
        raise GameError(
            f"external game {name!r}: a game needs exactly two agents, the environment has "
            f"{len(agents)} ({', '.join(map(str, agents)) or 'none'})"
        )
    return agents[0], agents[1]


def _seat_slices(obs_slices: Slices, seat: int) -> Mapping[str, tuple[int, int]] | None:
    """The user's named ranges for one seat (one mapping for both seats, or one per seat)."""
    return obs_slices[seat] if isinstance(obs_slices, Sequence) else obs_slices


def _user_layout(
    size: int, ranges: Mapping[str, tuple[int, int]], seat: int, seat_name: str, name: str
) -> ObsLayout:
    """The layout of the user's ``obs_slices`` for one seat; GameError naming the seat."""
    try:
        return ObsLayout.from_ranges(size, dict(ranges))
    except GameError as exc:
        raise GameError(f"external game {name!r}, seat {seat} ({seat_name}): {exc}") from None


def _seed_streams(seed: int | None, num_envs: int) -> list[np.random.Generator]:
    """One random stream per copy, from ``(seed, i)``, or fresh entropy for ``seed=None``."""
    if seed is not None and (not isinstance(seed, (int, np.integer)) or seed < 0):
        raise GameError(f"seed must be a non-negative integer or None, got {seed!r}")
    if seed is None:
        return [np.random.default_rng() for _ in range(num_envs)]
    return [np.random.default_rng([int(seed), i]) for i in range(num_envs)]


def _next_seed(rng: np.random.Generator) -> int:
    """The seed of a copy's next episode, drawn from its stream."""
    return int(rng.integers(_SEED_BOUND))


def _call_env(name: str, method: Callable[..., Any], what: str, *args: Any, **kwargs: Any) -> Any:
    """Call into a wrapped environment; what it raises becomes a GameError naming it."""
    try:
        return method(*args, **kwargs)
    except (KeyboardInterrupt, GameError):
        raise
    except BaseException as exc:  # SystemExit too: an environment must not end the process
        raise GameError(
            f"external game {name!r}: the environment's {what} raised {_describe(exc)}"
        ) from exc


def _as_reward(value: Any, name: str, agent: Any) -> float:
    """One agent's reward as a float; GameError when the environment gave something else."""
    try:
        return float(value)
    except (TypeError, ValueError):
        raise GameError(
            f"external game {name!r}: agent {agent!r}'s reward is {value!r}, not a number"
        ) from None


def _encode_one_hot(
    value: Any, space: spaces.Space, categories: list[int], name: str, agent: Any
) -> np.ndarray:
    """A Discrete or MultiDiscrete observation as concatenated one-hot vectors; GameError
    for a value that is not whole or is outside its space."""
    start = np.asarray(getattr(space, "start", 0)).reshape(-1)
    try:
        raw = np.asarray(value).reshape(-1)
        index = raw.astype(np.int64) - start
    except (TypeError, ValueError) as exc:
        raise GameError(
            f"external game {name!r}: agent {agent!r}'s observation {value!r} "
            f"is not a whole number of {space} ({type(exc).__name__}: {exc})"
        ) from None
    if (
        len(index) != len(categories)
        or (raw != raw.astype(np.int64)).any()
        or (index < 0).any()
        or (index >= np.asarray(categories)).any()
    ):
        raise GameError(
            f"external game {name!r}: agent {agent!r} was given the "
            f"observation {value!r}, which is not in its space {space}"
        )
    out = np.zeros(sum(categories), dtype=np.float32)
    offsets = np.cumsum([0, *categories[:-1]])
    out[offsets + index] = 1.0
    return out


def _render_copy(envs: Sequence[Any], env_index: int) -> np.ndarray | None:
    """Copy ``env_index``'s RGB frame when it was built with ``render_mode="rgb_array"``."""
    if not 0 <= env_index < len(envs):
        raise GameError(f"env_index must lie in [0, {len(envs)}), got {env_index}")
    env = envs[env_index]
    if getattr(env, "render_mode", None) != "rgb_array":
        return None
    frame = env.render()
    return None if frame is None else np.asarray(frame)


def _close_all(envs: Sequence[Any]) -> None:
    """Close every copy; one failing to close must not keep the others open."""
    for env in envs:
        with contextlib.suppress(Exception):
            env.close()


def _is_turn_based(env: Any) -> bool:
    """True for an AEC env not marked ``is_parallelizable``: its players must take turns."""
    if not isinstance(env, AECEnv):
        return False
    metadata = getattr(env, "metadata", None)
    return not (isinstance(metadata, Mapping) and metadata.get("is_parallelizable", False))


def pettingzoo_game(
    path: str,
    num_envs: int,
    obs_slices: Slices = None,
    env_kwargs: Mapping[str, Any] | None = None,
) -> Game:
    """The batched Game of the PettingZoo environment that ``"module:factory"`` builds.

    The first copy is built once and decides the adapter: an AEC environment that is not marked
    ``is_parallelizable`` becomes a
    :class:`~robustrl.games.pettingzoo_turns.PettingZooTurnGame` (the seats take turns),
    anything else a :class:`PettingZooGame` (both seats act at every step). That copy is handed
    on, not built again. Raises :class:`GameError` as the two adapters do.
    """
    factory = import_factory(path)
    kwargs = dict(env_kwargs or {})
    # A partial rather than a lambda, so a game of a module-level factory can be pickled.
    build = functools.partial(factory, **kwargs)
    _check_num_envs(num_envs, path)  # before anything is built
    first = _build_env(build, path)
    try:
        if _is_turn_based(first):
            from robustrl.games.pettingzoo_turns import PettingZooTurnGame

            return PettingZooTurnGame(
                build, num_envs, obs_slices=obs_slices, name=path, first=first
            )
        return PettingZooGame(build, num_envs, obs_slices=obs_slices, name=path, first=first)
    except BaseException:
        # The constructors close what they hold; this covers a failure before they took it.
        _close_all([first])
        raise


def _max_cycles(env: ParallelEnv) -> int:
    """The env's ``max_cycles`` (on the env or its unwrapped core), or 0 when it has none."""
    for candidate in (env, getattr(env, "unwrapped", None)):
        value = getattr(candidate, "max_cycles", None)
        if isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value > 0:
            return int(value)
    return 0


class PettingZooGame(Game):
    """``num_envs`` copies of a two-player PettingZoo environment, stepped as one batched Game.

    Build it with :meth:`from_import_path` (as ``robustrl.games.make`` does for an external game
    id) or directly from a zero-argument ``factory`` that returns a fresh environment.

    Seeding: ``reset(seed)`` gives copy ``i`` its own random stream derived from ``(seed, i)``;
    every episode of that copy, including the automatic resets, is seeded from that stream, so the
    same seed reproduces the same episodes. ``reset(None)`` draws fresh entropy.
    """

    def __init__(
        self,
        factory: Callable[[], Any],
        num_envs: int,
        obs_slices: Slices = None,
        name: str = "pettingzoo",
        *,
        first: Any = None,
    ) -> None:
        super().__init__(num_envs)
        _check_num_envs(self.num_envs, name)
        # An external game's id is its import path, so describe() and manifests name it.
        self.id = name  # type: ignore[misc]
        self._envs: list[ParallelEnv] = []
        build_copies(self, factory, first, as_parallel, obs_slices, name)
        self._rngs: list[np.random.Generator] | None = None
        self._obs: tuple[np.ndarray, np.ndarray] | None = None
        self._returns = np.zeros((self.num_envs, 2), dtype=np.float64)

    def _setup(self, obs_slices: Slices, name: str) -> None:
        """Read agents, spaces, layouts and the step limit from the first copy."""
        env = self._envs[0]
        agents = _two_agents(env, name)
        self.agents: tuple[Any, Any] = agents
        self.seat_names = (str(agents[0]), str(agents[1]))
        raw_obs = [env.observation_space(agent) for agent in agents]
        boxes = [_observation_box(raw_obs[k], name, agents[k]) for k in range(2)]
        self._raw_obs_spaces = (raw_obs[0], raw_obs[1])
        acts = [env.action_space(agent) for agent in agents]
        for space, agent in zip(acts, agents, strict=True):
            _check_action_space(space, name, agent)
        self.observation_spaces = (boxes[0], boxes[1])
        self.action_spaces = (acts[0], acts[1])
        layouts = []
        for seat, box in enumerate(boxes):
            size = box.shape[0]
            mine = _seat_slices(obs_slices, seat)
            if mine is None:
                layouts.append(ObsLayout.from_sizes(all=size))
                continue
            layouts.append(_user_layout(size, mine, seat, self.seat_names[seat], name))
        self.layouts = (layouts[0], layouts[1])
        self.symmetric = bool(raw_obs[0] == raw_obs[1] and acts[0] == acts[1])
        self.max_steps = _max_cycles(env)

    @classmethod
    def from_import_path(
        cls,
        path: str,
        num_envs: int,
        obs_slices: Slices = None,
        env_kwargs: Mapping[str, Any] | None = None,
    ) -> Game:
        """Build ``num_envs`` copies of the environment that ``"module:factory"`` returns.

        ``env_kwargs`` are passed to the factory (``{"continuous_actions": True}``);
        ``obs_slices`` names half-open ranges of each seat's observation (one mapping for both
        seats, or a sequence of two, one per seat; otherwise one slice,
        ``"all"``). Raises :class:`GameError` for anything that does not make a two-player
        PettingZoo environment with Box observations and Box or Discrete actions.

        An AEC environment that is not ``is_parallelizable`` gives a
        :class:`~robustrl.games.pettingzoo_turns.PettingZooTurnGame` (see
        :func:`pettingzoo_game`).
        """
        return pettingzoo_game(path, num_envs, obs_slices=obs_slices, env_kwargs=env_kwargs)

    # -- episodes -----------------------------------------------------------------------------

    def _flat(self, obs: Mapping[Any, Any], seat: int, fallback: np.ndarray | None) -> np.ndarray:
        """One agent's observation as a flat float32 vector (``fallback`` if the env gave none)."""
        agent = self.agents[seat]
        if agent not in obs:
            if fallback is None:
                raise GameError(
                    f"external game {self.id!r}: the environment gave no observation for "
                    f"agent {agent!r}"
                )
            return fallback
        categories = _one_hot_sizes(self._raw_obs_spaces[seat])
        if categories is not None:
            return self._one_hot(obs[agent], seat, categories)
        try:
            flat = np.asarray(obs[agent], dtype=np.float32).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise GameError(
                f"external game {self.id!r}: agent {agent!r}'s observation is not an array of "
                f"numbers ({type(exc).__name__}: {exc})"
            ) from None
        size = self.observation_spaces[seat].shape[0]
        if flat.shape[0] != size:
            raise GameError(
                f"external game {self.id!r}: agent {agent!r} was given an observation of "
                f"{flat.shape[0]} features, but its observation space has {size}"
            )
        return flat

    def _one_hot(self, value: Any, seat: int, categories: list[int]) -> np.ndarray:
        """A Discrete or MultiDiscrete observation as concatenated one-hot vectors."""
        space = self._raw_obs_spaces[seat]
        return _encode_one_hot(value, space, categories, self.id, self.agents[seat])

    def _reset_copy(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Start a new episode in copy ``i`` with the next seed of its stream."""
        assert self._rngs is not None
        seed = _next_seed(self._rngs[i])
        result = self._call(self._envs[i].reset, "reset()", seed=seed)
        # PettingZoo >= 1.24 returns (obs, infos); tolerate envs that still return obs alone.
        obs = result[0] if isinstance(result, tuple) else result
        self._returns[i] = 0.0
        return self._flat(obs, 0, None), self._flat(obs, 1, None)

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Start a new episode in every copy; copy ``i`` is seeded from ``(seed, i)``."""
        self._rngs = _seed_streams(seed, self.num_envs)
        firsts = [self._reset_copy(i) for i in range(self.num_envs)]
        self._obs = (
            np.stack([f[0] for f in firsts]).astype(np.float32, copy=False),
            np.stack([f[1] for f in firsts]).astype(np.float32, copy=False),
        )
        return self._obs[0].copy(), self._obs[1].copy()

    def _call(self, method: Callable[..., Any], what: str, *args: Any, **kwargs: Any) -> Any:
        """Call into the wrapped environment; what it raises becomes a GameError naming it."""
        return _call_env(self.id, method, what, *args, **kwargs)

    def _step_copy(
        self, env: ParallelEnv, actions: dict[Any, Any]
    ) -> tuple[Mapping[Any, Any], ...]:
        """One copy's ``step``: (observations, rewards, terminations, truncations), checked."""
        result = self._call(env.step, "step()", actions)
        if (
            not isinstance(result, tuple)
            or len(result) != 5
            or not all(isinstance(part, Mapping) for part in result[:4])
        ):
            raise GameError(
                f"external game {self.id!r}: the environment's step() must return five "
                "dicts (observations, rewards, terminations, truncations, infos), got "
                f"{type(result).__name__}"
                + (f" of length {len(result)}" if isinstance(result, tuple) else "")
            )
        return result[0], result[1], result[2], result[3]

    def _reward(self, rewards: Mapping[Any, Any], agent: Any) -> float:
        """One agent's reward as a float; GameError when the environment gave something else."""
        return _as_reward(rewards.get(agent, 0.0), self.id, agent)

    def _env_action(self, action: np.ndarray, seat: int) -> Any:
        """One copy's validated action in the form the environment expects."""
        if isinstance(self.action_spaces[seat], spaces.Discrete):
            return int(action)  # Python int: some envs index tables with it
        return np.array(action, copy=True)  # the env may keep it; later batches must not alias it

    def _step(self, action0: np.ndarray, action1: np.ndarray) -> StepResult:
        if self._obs is None:
            raise GameError("step() called before reset()")
        n = self.num_envs
        obs = (self._obs[0].copy(), self._obs[1].copy())
        final = (self._obs[0].copy(), self._obs[1].copy())
        reward = np.zeros((2, n), dtype=np.float32)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        outcome = np.full(n, ONGOING, dtype=np.int8)
        a_agent, b_agent = self.agents
        for i, env in enumerate(self._envs):
            actions = {
                a_agent: self._env_action(action0[i], 0),
                b_agent: self._env_action(action1[i], 1),
            }
            o, r, te, tr = self._step_copy(env, actions)
            for seat, agent in enumerate(self.agents):
                final[seat][i] = self._flat(o, seat, final[seat][i])
                reward[seat, i] = self._reward(r, agent)
            self._returns[i] += reward[:, i]
            term = any(bool(te.get(agent, False)) for agent in self.agents)
            trunc = any(bool(tr.get(agent, False)) for agent in self.agents)
            if not (term or trunc) and not env.agents:
                term = True  # the env ended the episode without saying how: nothing follows
            if term or trunc:
                terminated[i] = term
                truncated[i] = trunc and not term
                ret0, ret1 = self._returns[i]
                outcome[i] = WIN_0 if ret0 > ret1 else WIN_1 if ret1 > ret0 else TIE
                obs[0][i], obs[1][i] = self._reset_copy(i)
            else:
                obs[0][i], obs[1][i] = final[0][i], final[1][i]
        self._obs = obs
        return StepResult(
            obs=(obs[0].copy(), obs[1].copy()),
            reward=(reward[0], reward[1]),
            terminated=terminated,
            truncated=truncated,
            outcome=outcome,
            final_obs=final,
        )

    def render(self, env_index: int = 0) -> np.ndarray | None:
        """The copy's RGB frame when it was built with ``render_mode="rgb_array"``, else None."""
        return _render_copy(self._envs, env_index)

    def close(self) -> None:
        """Close every copy of the environment."""
        _close_all(self._envs)
        self._envs = []
