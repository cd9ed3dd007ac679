"""The batched two-player game protocol every robustrl game implements.

A :class:`Game` holds ``num_envs`` independent environments in arrays and steps them together.
Seat 0 and seat 1 each get an observation, a reward and an action per environment; finished
environments reset automatically, and the true last observation of a finished episode is kept in
``StepResult.final_obs`` so that PPO can bootstrap a truncated episode correctly.

Observations are given in each seat's own (mirrored) frame, so one policy can play either seat of
a symmetric game. Each seat declares an :class:`ObsLayout` of named slices; the guided attack
takes its victim-feature mask from the layout by name (``layout.mask("opponent")``), never from
hard-coded indices.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces

from robustrl.errors import GameError

#: ``StepResult.outcome`` values. ONGOING marks an environment whose episode did not end.
ONGOING, WIN_0, WIN_1, TIE = -1, 0, 1, 2
OUTCOME_NAMES = MappingProxyType({ONGOING: "ongoing", WIN_0: "win_0", WIN_1: "win_1", TIE: "tie"})


@dataclass(frozen=True)
class ObsLayout:
    """Named, non-overlapping slices of one seat's observation vector."""

    size: int
    slices: MappingProxyType[str, slice]

    @classmethod
    def from_sizes(cls, **sizes: int) -> ObsLayout:
        """Consecutive slices in keyword order: ``ObsLayout.from_sizes(self=4, opponent=4)``."""
        start, slices = 0, {}
        for name, size in sizes.items():
            if size < 0:
                raise ValueError(f"slice {name!r} has negative size {size}")
            slices[name] = slice(start, start + size)
            start += size
        return cls(start, MappingProxyType(slices))

    @classmethod
    def from_ranges(cls, size: int, ranges: dict[str, tuple[int, int]]) -> ObsLayout:
        """Slices given as half-open ``[start, stop)`` ranges of an observation of ``size``."""
        slices = {}
        taken = np.zeros(size, dtype=bool)
        for name, (start, stop) in ranges.items():
            if not 0 <= start < stop <= size:
                raise GameError(
                    f"observation slice {name!r} = [{start}, {stop}) does not fit an "
                    f"observation of size {size}"
                )
            if taken[start:stop].any():
                raise GameError(f"observation slice {name!r} overlaps another slice")
            taken[start:stop] = True
            slices[name] = slice(start, stop)
        return cls(size, MappingProxyType(slices))

    @property
    def names(self) -> tuple[str, ...]:
        """The slice names, in order."""
        return tuple(self.slices)

    def __contains__(self, name: object) -> bool:
        return name in self.slices

    def index(self, name: str) -> slice:
        """The slice called ``name``; GameError if the layout has none."""
        try:
            return self.slices[name]
        except KeyError:
            raise GameError(
                f"the observation layout has no slice {name!r}; it has {', '.join(self.names)}"
            ) from None

    def mask(self, *names: str) -> np.ndarray:
        """Boolean mask of shape ``(size,)``, true on the named slices' features (Eq. 14's M)."""
        mask = np.zeros(self.size, dtype=bool)
        for name in names:
            mask[self.index(name)] = True
        return mask


def action_mask_slice(layout: ObsLayout, space: spaces.Space) -> slice | None:
    """Where a seat's observation holds its legal-move mask: the layout's ``action_mask`` slice
    for a Discrete action space (one 0/1 entry per action), else None."""
    if isinstance(space, spaces.Discrete) and "action_mask" in layout:
        return layout.index("action_mask")
    return None


@dataclass
class StepResult:
    """What one batched step returns; every array has the batch size N as its first dimension.

    ``obs`` is already the first observation of the next episode for environments that finished
    (automatic reset); their last observation is in ``final_obs`` (equal to ``obs`` elsewhere).
    ``outcome`` is WIN_0, WIN_1 or TIE where an episode ended and ONGOING elsewhere.
    """

    obs: tuple[np.ndarray, np.ndarray]
    reward: tuple[np.ndarray, np.ndarray]
    terminated: np.ndarray
    truncated: np.ndarray
    outcome: np.ndarray
    final_obs: tuple[np.ndarray, np.ndarray]

    @property
    def done(self) -> np.ndarray:
        """Environments whose episode ended at this step, for either reason."""
        return self.terminated | self.truncated


def check_actions(action: Any, space: spaces.Space, num_envs: int, seat: int) -> np.ndarray:
    """Validate a batch of actions for one seat and return it in the game's dtype.

    Box actions must be a numeric array of shape ``(N, *space.shape)`` without NaN or infinity;
    values outside the bounds are clipped. Discrete actions must be integers of shape ``(N,)`` in
    ``[0, n)``. Anything else raises :class:`GameError` naming the seat and what was wrong.
    """
    array = np.asarray(action)
    if isinstance(space, spaces.Box):
        expected = (num_envs, *space.shape)
        if array.dtype == object or not (
            np.issubdtype(array.dtype, np.floating) or np.issubdtype(array.dtype, np.integer)
        ):
            raise GameError(f"seat {seat}: actions must be numeric, got dtype {array.dtype}")
        if array.shape != expected:
            raise GameError(f"seat {seat}: actions must have shape {expected}, got {array.shape}")
        array = array.astype(space.dtype, copy=False)
        if not np.isfinite(array).all():
            bad = np.flatnonzero(~np.isfinite(array).all(axis=tuple(range(1, array.ndim))))
            raise GameError(
                f"seat {seat}: actions contain NaN or infinity (environments {bad[:5].tolist()})"
            )
        # np.clip's result, without the wrappers that make it the slowest call of a step.
        return np.minimum(np.maximum(array, space.low), space.high)
    if isinstance(space, spaces.Discrete):
        if array.shape != (num_envs,):
            raise GameError(
                f"seat {seat}: actions must have shape ({num_envs},), got {array.shape}"
            )
        if np.issubdtype(array.dtype, np.floating):
            if not np.isfinite(array).all():
                raise GameError(f"seat {seat}: actions contain NaN or infinity")
            if not np.equal(np.round(array), array).all():
                raise GameError(f"seat {seat}: discrete actions must be whole numbers")
        elif not np.issubdtype(array.dtype, np.integer):
            raise GameError(f"seat {seat}: discrete actions must be integers, got {array.dtype}")
        array = array.astype(np.int64)
        low, high = space.start, space.start + space.n
        if ((array < low) | (array >= high)).any():
            raise GameError(f"seat {seat}: discrete actions must lie in [{low}, {high})")
        return array
    raise GameError(f"seat {seat}: unsupported action space {space}")


def observe_after_step(
    done: np.ndarray,
    observe: Callable[..., tuple[np.ndarray, np.ndarray]],
    reset_envs: Callable[[np.ndarray], None],
) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """A step's observations with automatic reset, and its final observations.

    ``observe(ids=None)`` reads both seats' observations (of the environments ``ids``);
    ``reset_envs(ids)`` starts new episodes there. The environments where ``done`` get their
    fresh episode's first observation; the final ones (a copy, taken before the reset) are
    the observations themselves when nothing ended.
    """
    obs = observe()
    if not done.any():
        return obs, obs
    final_obs = (obs[0].copy(), obs[1].copy())
    ids = np.flatnonzero(done)
    reset_envs(ids)
    fresh = observe(ids)
    for seat in range(2):
        obs[seat][ids] = fresh[seat]
    return obs, final_obs


class Game(ABC):
    """A batch of ``num_envs`` environments of one two-player game.

    Subclasses set ``observation_spaces``, ``action_spaces`` and ``layouts`` (one per seat) and
    implement :meth:`reset` and :meth:`_step`; :meth:`step` validates actions first.
    """

    #: The registry id of the game (``pong``, ``you_shall_not_pass``, ...).
    id: ClassVar[str] = ""
    #: Human names of the two seats, e.g. ("runner", "blocker").
    seat_names: tuple[str, str] = ("player_0", "player_1")
    #: True when both seats play the same role, so one policy can play either.
    symmetric: bool = True
    #: True when the seats take turns (:meth:`to_act` says whose turn it is).
    turn_based: bool = False

    @property
    def one_policy_plays_both_seats(self) -> bool:
        """Whether one policy plays either seat, each in its own frame: a symmetric
        simultaneous game. A turn-based game, even a symmetric one, is not: moving first and
        moving second are different games (self-play trains a policy per seat there)."""
        return bool(self.symmetric and not self.turn_based)

    def __init__(self, num_envs: int) -> None:
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise GameError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.num_envs = int(num_envs)
        self.observation_spaces: tuple[spaces.Box, spaces.Box]
        self.action_spaces: tuple[spaces.Space, spaces.Space]
        self.layouts: tuple[ObsLayout, ObsLayout]
        #: Steps after which an episode is truncated (outcome TIE unless the game says otherwise).
        self.max_steps: int = 0

    @abstractmethod
    def reset(self, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Start a new episode in every environment; returns the observations of both seats.

        The same seed gives the same sequence of episodes.
        """

    @abstractmethod
    def _step(self, action0: np.ndarray, action1: np.ndarray) -> StepResult:
        """Advance every environment by one step with already validated actions."""

    def step(self, action0: Any, action1: Any) -> StepResult:
        """Advance every environment by one step; finished ones reset automatically.

        Raises :class:`GameError` for actions of the wrong shape or dtype, or with NaN;
        out-of-range continuous actions are clipped to the action space.
        """
        a0 = check_actions(action0, self.action_spaces[0], self.num_envs, 0)
        a1 = check_actions(action1, self.action_spaces[1], self.num_envs, 1)
        return self._step(a0, a1)

    def to_act(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Which seat moves at the next :meth:`step`, per environment, or None if both do.

        Simultaneous games (every built-in one) return None: both seats act at every step.
        A turn-based game returns two boolean arrays of shape (N,), one per seat, true where
        that seat's action is the one the next step applies; the other seat's action at that
        step is ignored by the game, and a learner must not be trained on it.
        """
        return None

    def pause(self, paused: np.ndarray | None) -> None:  # noqa: B027 - optional hook
        """Stop doing the work of the environments where ``paused`` (N,) is true; None resumes all.

        An evaluation pauses the environments that have played their quota of episodes, so that
        waiting for the batch's longest episode does not cost every environment's physics. A game
        that can skip that work (the MuJoCo games) leaves a paused environment as it is: the next
        steps return its last observation, zero reward, no termination or truncation and outcome
        ONGOING, and its episode clock stands still. The other environments step exactly as they
        would have. The default ignores the call and steps every environment, so a caller must
        not use a paused environment's results in either case. :meth:`reset` resumes all.
        """

    def render(self, env_index: int = 0) -> np.ndarray | None:
        """An RGB image (H, W, 3) of one environment, or None where the game cannot render."""
        return None

    def close(self) -> None:  # noqa: B027 - optional hook; most games hold nothing to release
        """Release resources (threads, renderers). The game is unusable afterwards."""

    def __enter__(self) -> Game:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def describe(self) -> dict[str, Any]:
        """Spaces, layouts and settings, as recorded on policy cards and in manifests."""
        return {
            "id": self.id,
            "num_envs": self.num_envs,
            "seat_names": list(self.seat_names),
            "symmetric": self.symmetric,
            "max_steps": self.max_steps,
            "observation_shapes": [list(s.shape) for s in self.observation_spaces],
            "action_spaces": [repr(s) for s in self.action_spaces],
            "layouts": [
                {name: [sl.start, sl.stop] for name, sl in layout.slices.items()}
                for layout in self.layouts
            ],
        }


class PhysicsGame(Game):
    """A game whose episodes a seeded generator starts, one environment at a time, and whose
    environments can be paused (the MuJoCo games and gym_compete's).

    Subclasses implement :meth:`_reset_envs` (new episodes in some environments, drawing from
    ``self._rng``) and :meth:`observe` (both seats' observations, of some environments), and
    read ``self._paused`` in their step (None: every environment steps).
    """

    _rng: np.random.Generator
    _paused: np.ndarray | None = None

    @abstractmethod
    def _reset_envs(self, ids: np.ndarray) -> None:
        """Start new episodes in environments ``ids`` (sorted), drawing from ``self._rng``."""

    @abstractmethod
    def observe(self, ids: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Both seats' observations (of environments ``ids``; None: all)."""

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Start a new episode in every environment; the same seed gives the same episodes."""
        self._rng = np.random.default_rng(seed)
        self._paused = None
        self._reset_envs(np.arange(self.num_envs))
        return self.observe()

    def pause(self, paused: np.ndarray | None) -> None:
        """Skip the physics of the environments where ``paused`` is true (see Game.pause)."""
        if paused is None or not np.any(paused):
            self._paused = None
            return
        paused = np.asarray(paused, dtype=bool)
        if paused.shape != (self.num_envs,):
            raise GameError(f"pause: expected a mask of shape ({self.num_envs},), {paused.shape}")
        self._paused = paused.copy()
