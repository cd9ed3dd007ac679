"""A PettingZoo ``ParallelEnv`` view of one environment of a built-in robustrl game.

``robustrl.games.pettingzoo_env("pong")`` returns a :class:`ParallelView`, so tools written for
PettingZoo (its conformance tests, SuperSuit, other libraries' trainers) can drive robustrl's
games. The view holds a batched :class:`~robustrl.games.base.Game` of ``num_envs=1`` and
translates between dicts keyed by agent name and the game's per-seat arrays.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from robustrl.errors import GameError
from robustrl.games import game_spec, make
from robustrl.games.base import OUTCOME_NAMES, check_actions
from robustrl.specs import GameSpec

#: Upper bound (exclusive) of the seeds drawn for unseeded resets after a seeded one.
_SEED_BOUND = 2**31 - 1


class ParallelView(ParallelEnv[str, np.ndarray, Any]):
    """One environment of a robustrl game as a PettingZoo ``ParallelEnv``.

    The agents are the game's ``seat_names`` in seat order. When an episode ends, ``step``
    returns the episode's true last observation (the game's ``final_obs``, not the first
    observation of the automatically reset episode), puts ``{"outcome": "win_0" | "win_1" |
    "tie"}`` in every agent's info, and empties ``agents``; call ``reset`` to play again.

    ``max_cycles`` starts as the game's own step limit; setting it lower (as PettingZoo's
    ``parallel_api_test`` does) truncates episodes after that many steps, with outcome "tie".

    Seeding follows Gymnasium: ``reset(seed=s)`` seeds the game, and a later ``reset()`` without
    a seed continues from a stream derived from ``s``, so a seeded run is reproducible.
    """

    def __init__(
        self, spec: GameSpec | str | dict[str, Any], render_mode: str | None = None, **kwargs: Any
    ) -> None:
        spec = game_spec(spec)
        if render_mode is not None and render_mode not in ("rgb_array",):
            raise GameError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.spec = spec
        self.render_mode = render_mode
        self.game = make(spec, num_envs=1, **kwargs)
        self.metadata = {
            "render_modes": ["rgb_array"],
            "name": spec.id,
            "is_parallelizable": True,
        }
        self.possible_agents: list[str] = list(self.game.seat_names)
        self.agents: list[str] = []
        self._seat = {agent: seat for seat, agent in enumerate(self.possible_agents)}
        # PettingZoo requires the very same space object on every call (seeding an action space
        # must stick), so the spaces are looked up in fixed dicts.
        self._observation_spaces = {
            agent: self.game.observation_spaces[seat] for agent, seat in self._seat.items()
        }
        self._action_spaces = {
            agent: self.game.action_spaces[seat] for agent, seat in self._seat.items()
        }
        self.max_cycles: int = int(self.game.max_steps)
        self._steps = 0
        self._rng: np.random.Generator | None = None
        self._obs: tuple[np.ndarray, np.ndarray] | None = None

    def observation_space(self, agent: str) -> spaces.Space:
        """The observation space of ``agent`` (the same object on every call)."""
        self._seat_of(agent)  # GameError for an unknown agent
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        """The action space of ``agent`` (the same object on every call)."""
        self._seat_of(agent)  # GameError for an unknown agent
        return self._action_spaces[agent]

    def _seat_of(self, agent: str) -> int:
        try:
            return self._seat[agent]
        except KeyError:
            raise GameError(
                f"unknown agent {agent!r}; the agents are {', '.join(self.possible_agents)}"
            ) from None

    def _split(self, obs: tuple[np.ndarray, np.ndarray]) -> dict[str, np.ndarray]:
        """Per-agent copies of environment 0's observations (the game reuses its arrays)."""
        return {agent: np.array(obs[seat][0], copy=True) for agent, seat in self._seat.items()}

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start a new episode; ``options`` is accepted for API compatibility and ignored."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            game_seed: int | None = seed
        elif self._rng is not None:
            game_seed = int(self._rng.integers(_SEED_BOUND))
        else:
            game_seed = None
        self._obs = self.game.reset(game_seed)
        self.agents = list(self.possible_agents)
        self._steps = 0
        return self._split(self._obs), {agent: {} for agent in self.agents}

    def _batched_actions(self, actions: dict[str, Any]) -> list[np.ndarray]:
        """The two agents' actions as batches of one, validated with the agent's name in errors."""
        if not isinstance(actions, dict):
            raise GameError(f"actions must be a dict keyed by agent, got {type(actions).__name__}")
        unknown = sorted(map(str, set(actions) - set(self.possible_agents)))
        if unknown:
            raise GameError(
                f"actions for unknown agents {', '.join(unknown)}; "
                f"the agents are {', '.join(self.possible_agents)}"
            )
        batches = []
        for seat, agent in enumerate(self.possible_agents):
            if agent not in actions:
                raise GameError(f"no action given for agent {agent!r}")
            space = self.game.action_spaces[seat]
            action = np.asarray(actions[agent])
            if action.shape != space.shape:
                raise GameError(
                    f"agent {agent!r}: the action must have shape {space.shape}, got {action.shape}"
                )
            try:
                batches.append(check_actions(action[None], space, 1, seat))
            except GameError as exc:
                # check_actions speaks of seats and batches; name the agent instead.
                raise GameError(f"agent {agent!r}: {str(exc).split(': ', 1)[-1]}") from None
        return batches

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """Advance one step with one action per agent; see the class docstring for episode ends."""
        if self._obs is None:
            raise GameError("step() called before reset()")
        if not self.agents:
            raise GameError("the episode is over; call reset() before stepping again")
        a0, a1 = self._batched_actions(actions)
        result = self.game.step(a0, a1)
        self._steps += 1
        terminated = bool(result.terminated[0])
        truncated = bool(result.truncated[0])
        outcome = OUTCOME_NAMES[int(result.outcome[0])]
        if not (terminated or truncated) and 0 < self.max_cycles <= self._steps:
            # Cut short by the view's own limit (a timeout, so a tie, as in the games); the game
            # is left mid-episode and reset() restarts it.
            truncated, outcome = True, "tie"
        done = terminated or truncated
        obs = self._split(result.final_obs if done else result.obs)
        self._obs = result.obs
        rewards = {agent: float(result.reward[seat][0]) for agent, seat in self._seat.items()}
        infos: dict[str, dict[str, Any]] = {agent: {} for agent in self.possible_agents}
        if done:
            infos = {agent: {"outcome": outcome} for agent in self.possible_agents}
            self.agents = []
        return (
            obs,
            rewards,
            dict.fromkeys(self.possible_agents, terminated),
            dict.fromkeys(self.possible_agents, truncated),
            infos,
        )

    def render(self) -> np.ndarray | None:
        """The environment's RGB frame (H, W, 3) with ``render_mode="rgb_array"``, else None."""
        if self.render_mode is None:
            return None
        return self.game.render(0)

    def close(self) -> None:
        """Release the game's resources."""
        self.game.close()
