"""check_game: the built-in games and the PettingZoo adapter pass it; broken games fail it."""

from __future__ import annotations

import dataclasses
import re
import time
from collections.abc import Callable
from types import MappingProxyType
from typing import Any

import numpy as np
import pytest
from gymnasium import spaces

from robustrl.errors import GameError
from robustrl.games import ONGOING, WIN_0, Game, ObsLayout, StepResult, make
from robustrl.games.pong import Pong
from robustrl.games.testing import GameCheckError, check_game

PUSH = "mpe2.simple_push_v3:parallel_env"


# -- the games that ship pass ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("game", "kwargs", "budget"),
    [
        ("pong", {}, 2.0),
        ("you_shall_not_pass", {"body": "ant"}, 10.0),
        ("sumo", {"body": "ant"}, 10.0),
        ("you_shall_not_pass", {"body": "humanoid"}, 20.0),
        ("sumo", {"body": "humanoid"}, 20.0),
        ({"id": PUSH, "trust": True}, {"continuous_actions": True}, 5.0),
        ({"id": PUSH, "trust": True}, {}, 5.0),  # Discrete(5) actions
    ],
    ids=["pong", "ysnp-ant", "sumo-ant", "ysnp-humanoid", "sumo-humanoid", "push", "push-discrete"],
)
def test_shipped_games_pass_check_game(game: Any, kwargs: dict, budget: float) -> None:
    built = make(game, num_envs=4, seed=0, **kwargs)
    start = time.perf_counter()
    check_game(built)
    # Cheap enough for every game's own tests: about 0.15 s for pong, 1.5-2 s for the MuJoCo
    # games with N = 4; the bounds leave room for a loaded machine.
    assert time.perf_counter() - start < budget


def test_check_game_closes_the_game_and_takes_steps_and_seed() -> None:
    closed = []

    class Counted(Pong):
        def close(self) -> None:
            closed.append(True)

    check_game(Counted(num_envs=2), steps=30, seed=5)
    assert closed == [True, True]  # close() is called twice: it must be safe to repeat
    with pytest.raises(ValueError, match="steps must be a positive integer"):
        check_game(Pong(num_envs=2), steps=0)
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        check_game(Pong(num_envs=2), seed=-1)
    with pytest.raises(GameCheckError, match=r"is not a robustrl\.games\.Game"):
        check_game(object())  # type: ignore[arg-type]
    assert issubclass(GameCheckError, AssertionError)


# -- small games written for these tests -------------------------------------------------------

#: DiscretePong's actions: stay, forward, back, up, down (as pong's continuous targets).
MOVES = np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1]], dtype=np.float32)


class DiscretePong(Pong):
    """Pong with Discrete(5) actions, a user's own Game with a Discrete action space."""

    id = "discrete_pong"

    def __init__(self, num_envs: int = 1, max_steps: int = 400) -> None:
        super().__init__(num_envs, max_steps=max_steps)
        self.action_spaces = (spaces.Discrete(5), spaces.Discrete(5))

    def _step(self, action0: np.ndarray, action1: np.ndarray) -> StepResult:
        return super()._step(MOVES[action0], MOVES[action1])


class FixedStarts(Pong):
    """Pong whose rounds always start the same way, whatever the seed."""

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        return super().reset(0)


def test_a_discrete_game_and_fixed_starts_pass() -> None:
    check_game(DiscretePong(num_envs=4))
    with pytest.raises(GameCheckError, match="the game ignores the seed"):
        check_game(FixedStarts(num_envs=4))
    check_game(FixedStarts(num_envs=4), random_starts=False)


# -- broken games, one property at a time ------------------------------------------------------


def _replace(result: StepResult, **fields: Any) -> StepResult:
    return dataclasses.replace(result, **fields)


class WrongObsShape(Pong):
    def _observe(self) -> tuple[np.ndarray, np.ndarray]:
        obs0, obs1 = super()._observe()
        return obs0[:, :12], obs1[:, :12]


class WrongObsDtype(Pong):
    def _observe(self) -> tuple[np.ndarray, np.ndarray]:
        obs0, obs1 = super()._observe()
        return obs0.astype(np.float64), obs1.astype(np.float64)


class NanObservation(Pong):
    def _observe(self) -> tuple[np.ndarray, np.ndarray]:
        obs0, obs1 = super()._observe()
        if self.t[2] == 3:  # env 2's third step: the ball's y seen from seat 1
            obs1[2, 9] = np.nan
        return obs0, obs1


class OutOfBoundsObservation(Pong):
    def __init__(self, num_envs: int) -> None:
        super().__init__(num_envs)
        box = spaces.Box(-0.5, 0.5, (13,), np.float32)
        self.observation_spaces = (box, box)


class OutcomeNotSet(Pong):
    def _step(self, action0: np.ndarray, action1: np.ndarray) -> StepResult:
        result = super()._step(action0, action1)
        result.outcome[result.done] = ONGOING
        return result


class OutcomeWithoutEnd(Pong):
    def _step(self, action0: np.ndarray, action1: np.ndarray) -> StepResult:
        result = super()._step(action0, action1)
        result.outcome[1] = WIN_0
        return result


class FinalObsNotKept(Pong):
    def _step(self, action0: np.ndarray, action1: np.ndarray) -> StepResult:
        result = super()._step(action0, action1)
        return _replace(result, final_obs=result.obs)


class FinalObsWrongWhileRunning(Pong):
    def _step(self, action0: np.ndarray, action1: np.ndarray) -> StepResult:
        result = super()._step(action0, action1)
        return _replace(result, final_obs=(np.zeros_like(result.obs[0]), result.final_obs[1]))


class NoAutoreset(Pong):
    def _serve(self, envs: np.ndarray, alternate: bool = True) -> None:
        if not alternate:  # reset() still serves; a finished round is never restarted
            super()._serve(envs, alternate)


class StuckDone(Pong):
    """Restarts the round but not its clock, and hides the time feature: done forever."""

    def __init__(self, num_envs: int) -> None:
        super().__init__(num_envs, max_steps=20)

    def _serve(self, envs: np.ndarray, alternate: bool = True) -> None:
        clock = self.t.copy()
        super()._serve(envs, alternate)
        if alternate:
            self.t[envs] = clock[envs]

    def _observe(self) -> tuple[np.ndarray, np.ndarray]:
        obs0, obs1 = super()._observe()
        obs0[:, 12] = obs1[:, 12] = 0.5
        return obs0, obs1


class UnseededReset(Pong):
    def reset(self, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        return super().reset(None)


class UnseededAutoreset(Pong):
    def _serve(self, envs: np.ndarray, alternate: bool = True) -> None:
        if alternate:
            self._rng = np.random.default_rng()  # the next rounds are no longer reproducible
        super()._serve(envs, alternate)


class NeverTruncates(Pong):
    """Declares max_steps = 10 but lets rounds run on."""

    def __init__(self, num_envs: int) -> None:
        super().__init__(num_envs, max_steps=10)

    def _step(self, action0: np.ndarray, action1: np.ndarray) -> StepResult:
        self.max_steps = 10_000
        try:
            return super()._step(action0, action1)
        finally:
            self.max_steps = 10


class AcceptsNanActions(Pong):
    def step(self, action0: Any, action1: Any) -> StepResult:
        array = np.asarray(action0)
        if array.dtype.kind == "f":
            action0 = np.nan_to_num(array)
        return super().step(action0, action1)


class RefusesOutOfRangeActions(Pong):
    def step(self, action0: Any, action1: Any) -> StepResult:
        array = np.asarray(action0)
        if array.dtype.kind == "f" and array.size and np.nanmax(np.abs(array)) > 1.0:
            raise GameError("seat 0: actions must lie in [-1, 1]")
        return super().step(action0, action1)


class ChangesStateBeforeChecking(Pong):
    def step(self, action0: Any, action1: Any) -> StepResult:
        self.t += 1  # the clock runs even when the actions are then refused
        return super().step(action0, action1)


class ClipsDiscreteActions(DiscretePong):
    def step(self, action0: Any, action1: Any) -> StepResult:
        array = np.asarray(action0)
        if array.dtype.kind in "iu":
            action0 = np.clip(array, 0, 4)
        return super().step(action0, action1)


class WrongLayoutSize(Pong):
    def __init__(self, num_envs: int) -> None:
        super().__init__(num_envs)
        layout = ObsLayout.from_sizes(self=4, opponent=4, ball=4)
        self.layouts = (layout, layout)


class OverlappingLayout(Pong):
    def __init__(self, num_envs: int) -> None:
        super().__init__(num_envs)
        slices = MappingProxyType({"self": slice(0, 8), "opponent": slice(4, 13)})
        self.layouts = (self.layouts[0], ObsLayout(13, slices))


class IntegerRewards(Pong):
    def _step(self, action0: np.ndarray, action1: np.ndarray) -> StepResult:
        result = super()._step(action0, action1)
        return _replace(result, reward=tuple(r.astype(np.int64) for r in result.reward))


class IntegerTerminated(Pong):
    def _step(self, action0: np.ndarray, action1: np.ndarray) -> StepResult:
        result = super()._step(action0, action1)
        return _replace(result, terminated=result.terminated.astype(np.int8))


class AsymmetricButSymmetric(Pong):
    def __init__(self, num_envs: int) -> None:
        super().__init__(num_envs)
        wide = spaces.Box(-10.0, 10.0, (13,), np.float32)
        self.observation_spaces = (self.observation_spaces[0], wide)


class BadDescribe(Pong):
    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "scale": np.float32(1.0)}


class SameSeatNames(Pong):
    seat_names = ("left", "left")


class NoMaxSteps(Pong):
    def __init__(self, num_envs: int) -> None:
        super().__init__(num_envs)
        self.max_steps = 0


BROKEN: list[tuple[str, Callable[[int], Game], str]] = [
    (
        "obs shape",
        WrongObsShape,
        r"reset\(\), seat 0 \(player_0\): the observation has shape "
        r"\(4, 12\), expected \(4, 13\)",
    ),
    (
        "obs dtype",
        WrongObsDtype,
        r"reset\(\), seat 0 \(player_0\): the observation has dtype "
        r"float64, expected float32",
    ),
    (
        "NaN observation",
        NanObservation,
        r"step 3, seat 1 \(player_1\), env 2: obs feature 9 "
        r"\(layout slice 'ball'\) is nan; observations must be finite",
    ),
    (
        "obs out of bounds",
        OutOfBoundsObservation,
        r"outside observation_spaces\[0\]'s bounds "
        r"\[-0\.5, 0\.5\]",
    ),
    (
        "outcome not set where done",
        OutcomeNotSet,
        r"env \d: the episode ended \(terminated=True"
        r".*\) but outcome is ONGOING",
    ),
    (
        "outcome set where not done",
        OutcomeWithoutEnd,
        r"step 1, env 1: outcome is WIN_0 but "
        r"the episode did not end",
    ),
    (
        "final_obs not kept",
        FinalObsNotKept,
        r"the episode ended but final_obs equals obs, the "
        r"next episode's first observation",
    ),
    (
        "final_obs wrong while running",
        FinalObsWrongWhileRunning,
        r"step 1, seat 0 \(player_0\),"
        r" env 0: final_obs differs from obs .* although the episode did not end",
    ),
    ("no autoreset", NoAutoreset, r"obs is not a fresh first observation.*\(automatic reset\)"),
    (
        "stuck done",
        StuckDone,
        r"step 24, env \d: the episode ended at each of the last 5 steps"
        r".*stuck done",
    ),
    (
        "non-deterministic reset",
        UnseededReset,
        r"reset\(seed=0\) again, seat 0 \(player_0\), "
        r"env 0: the same seed gave different first observations",
    ),
    (
        "non-deterministic autoreset",
        UnseededAutoreset,
        r"after reset\(seed=0\) again.*the same "
        r"seed and actions gave a different obs.*automatic resets included",
    ),
    (
        "never truncating",
        NeverTruncates,
        r"step 10, env 0: the episode has run 10 steps, "
        r"max_steps is 10, and it was neither truncated nor terminated",
    ),
    (
        "accepts NaN actions",
        AcceptsNanActions,
        r"seat 0 \(player_0\): step\(\) accepted "
        r"actions containing NaN; it must raise robustrl.errors.GameError",
    ),
    (
        "refuses out-of-range actions",
        RefusesOutOfRangeActions,
        r"seat 0 \(player_0\): step\(\)"
        r" refused actions outside the Box action space \(3 for bounds \[-1, 1\]\).*clipped",
    ),
    (
        "refused step changes state",
        ChangesStateBeforeChecking,
        r"step\(\) after refused steps "
        r"gave a different obs.*a refused step must leave the game unchanged",
    ),
    (
        "accepts out-of-range discrete actions",
        ClipsDiscreteActions,
        r"seat 0 \(player_0\): "
        r"step\(\) accepted actions above the range \[0, 5\) \(5\)",
    ),
    (
        "layout size",
        WrongLayoutSize,
        r"layouts\[0\]\.size is 12 but observation_spaces\[0\] "
        r"has 13 features",
    ),
    (
        "overlapping layout",
        OverlappingLayout,
        r"layouts\[1\] slices 'self' and 'opponent' "
        r"overlap",
    ),
    (
        "integer rewards",
        IntegerRewards,
        r"step 1, seat 0 \(player_0\): reward must be a float "
        r"array, got int64",
    ),
    (
        "integer terminated",
        IntegerTerminated,
        r"step 1: terminated must be a bool array, got "
        r"int8",
    ),
    (
        "symmetric with different spaces",
        AsymmetricButSymmetric,
        r"symmetric is True but the "
        r"seats' observation spaces differ",
    ),
    ("describe not JSON", BadDescribe, r"describe\(\) is not JSON-serializable"),
    ("seat names", SameSeatNames, r"seat_names must be two distinct non-empty strings"),
    ("max_steps", NoMaxSteps, r"max_steps must be a positive int"),
]


@pytest.mark.parametrize(("case", "broken", "message"), BROKEN, ids=[b[0] for b in BROKEN])
def test_broken_games_fail_with_a_precise_message(
    case: str, broken: Callable[[int], Game], message: str
) -> None:
    with pytest.raises(GameCheckError) as caught:
        check_game(broken(4))
    text = str(caught.value)
    label = getattr(broken, "id", "pong")
    assert text.startswith(f"check_game({label}): "), text
    assert re.search(message, text), f"{case}: {text}"
