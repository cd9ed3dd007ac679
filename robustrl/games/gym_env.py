"""A Gymnasium single-agent view of one seat of a game, with the other seat's player embedded.

Lets single-agent libraries (Stable-Baselines3 and others) train against robustrl games: the
opponent is any :class:`~robustrl.policies.actor.Actor`-like object with ``act(obs)``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from robustrl.games.pettingzoo_view import ParallelView


class OpponentEnv(gym.Env):
    """Seat ``seat`` of a :class:`ParallelView` as a Gymnasium env against ``opponent``.

    The episode ends when the view's episode ends; ``info["outcome"]`` then says who won.
    """

    metadata = {"render_modes": ["rgb_array"]}  # noqa: RUF012 - gymnasium reads a class dict

    def __init__(
        self, view: ParallelView, seat: int, opponent: Any, deterministic: bool = True
    ) -> None:
        self.view, self.seat, self.opponent = view, seat, opponent
        self.deterministic = deterministic
        self.me = view.possible_agents[seat]
        self.other = view.possible_agents[1 - seat]
        self.observation_space = view.observation_space(self.me)
        self.action_space = view.action_space(self.me)
        self._other_obs: np.ndarray | None = None

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        obs, infos = self.view.reset(seed=seed, options=options)
        self._other_obs = obs[self.other]
        return obs[self.me], infos[self.me]

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        assert self._other_obs is not None, "call reset() first"
        theirs = self.opponent.act(self._other_obs[None], deterministic=self.deterministic)[0]
        obs, rewards, terminated, truncated, infos = self.view.step(
            {self.me: action, self.other: theirs}
        )
        self._other_obs = obs[self.other]
        return (
            obs[self.me],
            float(rewards[self.me]),
            bool(terminated[self.me]),
            bool(truncated[self.me]),
            infos[self.me],
        )

    def render(self) -> np.ndarray | None:
        return self.view.game.render(0)
