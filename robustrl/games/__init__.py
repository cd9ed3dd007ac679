"""Batched two-player games, their PettingZoo views, and adapters for external PettingZoo envs.

``make("pong", num_envs=64, seed=0)`` builds a built-in game; ``make(GameSpec(...))`` also takes
an external PettingZoo environment named by import path (``mpe2.simple_push_v3:parallel_env``;
a turn-based AEC one such as ``pettingzoo.classic.connect_four_v3:env`` too).
An external game is code that robustrl imports and calls, so it needs trust:
``make({"id": "mpe2.simple_push_v3:parallel_env", "trust": True})`` or ``make(..., trust=True)``.
"""

from __future__ import annotations

from typing import Any

from pydantic import ValidationError

from robustrl.errors import GameError
from robustrl.games.base import (
    ONGOING,
    OUTCOME_NAMES,
    TIE,
    WIN_0,
    WIN_1,
    Game,
    ObsLayout,
    StepResult,
    check_actions,
)
from robustrl.imports import resolve
from robustrl.specs import BUILTIN_GAMES, TRUST_CONTEXT_KEY, GameSpec

#: Built-in game id -> "module:class", imported on first use (MuJoCo is not loaded for pong).
_BUILTIN: dict[str, str] = {
    "pong": "robustrl.games.pong:Pong",
    "you_shall_not_pass": "robustrl.games.mujoco_games:YouShallNotPass",
    "sumo": "robustrl.games.mujoco_games:Sumo",
    "gym_compete/you_shall_not_pass": "robustrl.games.gym_compete:YouShallNotPassHumans",
    "gym_compete/run_to_goal_humans": "robustrl.games.gym_compete:RunToGoalHumans",
    "gym_compete/run_to_goal_ants": "robustrl.games.gym_compete:RunToGoalAnts",
    "gym_compete/sumo_humans": "robustrl.games.gym_compete_sumo:SumoHumans",
    "gym_compete/sumo_ants": "robustrl.games.gym_compete_sumo:SumoAnts",
    "gym_compete/kick_and_defend": "robustrl.games.gym_compete_kick:KickAndDefend",
}
assert set(_BUILTIN) == set(BUILTIN_GAMES)


def game_spec(game: str | GameSpec | dict[str, Any], *, trust: bool = False) -> GameSpec:
    """Normalize a game id, mapping or spec into a GameSpec; GameError if it is not valid.

    An external game (an import path) needs ``trust: true`` in its mapping, or ``trust`` here;
    without it this raises before anything is imported.
    """
    if isinstance(game, GameSpec):
        return game
    try:
        return GameSpec.model_validate(game, context={TRUST_CONTEXT_KEY: True} if trust else None)
    except ValidationError as exc:
        messages = "; ".join(e["msg"].removeprefix("Value error, ") for e in exc.errors())
        raise GameError(messages) from None


def make(
    game: str | GameSpec | dict[str, Any],
    num_envs: int = 1,
    seed: int | None = None,
    *,
    trust: bool = False,
    **kwargs: Any,
) -> Game:
    """Build ``num_envs`` environments of a game and reset them with ``seed``.

    ``kwargs`` are merged over the spec's own ``kwargs`` (for example ``body="humanoid"``).
    ``trust`` allows an external game given without ``trust: true`` (see :func:`game_spec`).
    Raises :class:`GameError` for an unknown game, an untrusted external one, or bad arguments.
    """
    spec = game_spec(game, trust=trust)
    options = {**spec.kwargs, **kwargs}
    if spec.is_builtin:
        cls = resolve(_BUILTIN[spec.id])
        try:
            instance = cls(num_envs=num_envs, **options)
        except TypeError as exc:
            raise GameError(f"game {spec.id!r}: {exc}") from None
    else:
        from robustrl.games.pettingzoo_adapter import pettingzoo_game

        # A parallel (or parallelizable AEC) env gives a PettingZooGame, a turn-based AEC env
        # (connect four, chess...) a PettingZooTurnGame.
        instance = pettingzoo_game(
            spec.id, num_envs=num_envs, obs_slices=spec.obs_slices, env_kwargs=options
        )
    if spec.illegal_moves == "error" and hasattr(instance, "illegal_moves"):
        instance.stop_on_illegal = True
    instance.reset(seed)
    return instance


def pettingzoo_env(game: str | GameSpec | dict[str, Any], **kwargs: Any) -> Any:
    """A PettingZoo ``ParallelEnv`` (one environment) of a built-in game."""
    from robustrl.games.pettingzoo_view import ParallelView

    render_mode = kwargs.pop("render_mode", None)
    return ParallelView(game_spec(game), render_mode=render_mode, **kwargs)


__all__ = [
    "ONGOING",
    "OUTCOME_NAMES",
    "TIE",
    "WIN_0",
    "WIN_1",
    "Game",
    "GameError",
    "ObsLayout",
    "StepResult",
    "check_actions",
    "game_spec",
    "make",
    "pettingzoo_env",
]
