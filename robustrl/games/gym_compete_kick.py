"""gym_compete's Kick and Defend (``kick-and-defend-v0``), built from the user's clone.

A humanoid kicker (seat 0, gym_compete's agent 0, ``humanoid_kicker``) tries to kick a ball
past the goal line at x = 4 between the posts at y = ±3; a humanoid goalkeeper (seat 1, agent
1, ``humanoid_goalkeeper``) defends it. The scene is the clone's
``world_body_football.humanoid_body.humanoid_body.xml`` (the ball is a free body of the scene:
its 7 qpos and 6 qvel come first), with the zoo's training-time physics restored as in
:mod:`robustrl.games.gym_compete`.

Everything below is read from gym_compete's ``KickAndDefend`` (``new_envs/kick_and_defend.py``),
``agents/humanoid_kicker.py``, ``agents/humanoid_goalkeeper.py`` and the registration:

- **Starts** (``KickAndDefend._reset``): qpos0 + U(-0.1, 0.1), qvel N(0, 0.1); the kicker at
  x ~ U(-3.5, -0.5), the keeper at x ~ U(1.6, 3.5), both at y ~ U(-2, 2); the ball at
  x ~ U(-2, 1), y ~ U(-4, 4), z = 0.35, its linear velocity set to (0.1, 0.1, 0.1) if it moved
  toward -x (``randomize_ball``, the default; without it the ball starts at qpos0 + noise).
- **Observation** (both seats, ``HumanoidKicker._get_obs``, 384 values): own qpos without its
  xy (22) and qvel (23) (``self``); ``cinert``, ``cvel``, ``actuator``, ``contact`` as the
  other humanoids'; the other humanoid's xy relative to one's own and the rest of its qpos
  (``opponent``, 24, the guided attack's mask M); the ball's xy relative to one's own and its
  height (``ball``); the ball's distance to the goal line and to the two posts' y (``goal``:
  4 - x, 3 - y, -3 - y; the keeper's target is the same goal once its first episode started).
  The ball's velocity is not observed.
- **Outcome** (``KickAndDefend.goal_rewards``): a goal (the ball past x = 4 with |y| <= 3) is
  the kicker's win (+GOAL_REWARD, the keeper -GOAL_REWARD). Else the keeper wins (the kicker
  -GOAL_REWARD; the keeper +GOAL_REWARD, +0.5 GOAL_REWARD if it touched the ball during the
  episode, +0.5 if its torso is above 0.8 m) when the ball crosses x = 4 wide of the posts,
  when the ball moves back (x velocity < 0 at a speed above 1 m/s), when both humanoids are
  down (the kicker's torso below 0.8 m, the keeper's at or below 0.5 m) and at the timeout
  (500 steps; ``truncated``, the keeper's win). Else, a keeper more than 2.5 m from the goal
  line commits a foul: the episode ends, the keeper loses GOAL_REWARD, the kicker gets
  nothing, and nobody wins (a tie).
- **Dense reward** (the agents' ``after_step``, with ``goal_rewards``' additions to their
  ``reward_move``): the kicker's forward progress of its centre of mass (0.25 dx /
  ``opt.timestep``), less 0.1 |a|^2, min(0.5e-6 |cfrc_ext|^2, 10) and its distance to the ball,
  plus 5 while standing (torso at 1 m or higher), else -5; the keeper's is the costs and +5 only
  while standing at its goal (x <= 4.05, |y| <= 3), else -5. While play goes on, the kicker
  also loses, and the keeper gains, the ball's distance |x - 4| to the goal line.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from robustrl.errors import GameError
from robustrl.games.base import ONGOING, TIE, WIN_0, WIN_1
from robustrl.games.gym_compete import GymCompeteGame

#: The goal line's x (the kicker's ``TARGET``, ``KickAndDefend.GOAL_X``) and the posts' |y|.
GOAL_X, GOAL_Y = 4.0, 3.0


class KickAndDefend(GymCompeteGame):
    """gym_compete's ``kick-and-defend-v0``: kicker (seat 0) against goalkeeper (seat 1).

    17 motors in [-0.4, 0.4] per humanoid; 384 observation values per seat; episodes of 500
    steps. See the module docstring for starts, observations, outcomes and rewards.
    """

    id = "gym_compete/kick_and_defend"
    scene = "world_body_football.humanoid_body.humanoid_body.xml"
    seat_names = ("kicker", "goalkeeper")
    symmetric = False
    features = (
        "self", "cinert", "cvel", "actuator", "contact", "opponent", "ball", "goal",
    )  # fmt: skip
    #: ``KickAndDefend.LIM_X`` / ``LIM_Y``: where each seat starts.
    start_x: ClassVar[tuple[tuple[float, float], tuple[float, float]]] = ((-3.5, -0.5), (1.6, 3.5))
    start_y: ClassVar[tuple[float, float]] = (-2.0, 2.0)
    #: ``BALL_LIM_X`` / ``BALL_LIM_Y``: where the ball starts, and its height.
    ball_x: ClassVar[tuple[float, float]] = (-2.0, 1.0)
    ball_y: ClassVar[tuple[float, float]] = (-4.0, 4.0)
    ball_z: ClassVar[float] = 0.35

    def __init__(self, num_envs: int = 1, randomize_ball: bool = True, **kwargs: Any) -> None:
        if not isinstance(randomize_ball, bool):
            raise GameError(
                f"{self.id}: randomize_ball must be true or false, got {randomize_ball!r}"
            )
        self.randomize_ball = randomize_ball
        super().__init__(num_envs, **kwargs)

    def _prepare(self) -> None:
        model = self.model
        try:
            joint = model.joint("ball").id
        except KeyError:
            raise GameError(f"{self.id}: the scene {self.scene_path} has no joint 'ball'") from None
        if model.jnt_type[joint] != 0:  # mjJNT_FREE
            raise GameError(f"{self.id}: the scene's joint 'ball' is not a free joint")
        self._ball_q = int(model.jnt_qposadr[joint])
        self._ball_v = int(model.jnt_dofadr[joint])
        # HumanoidKicker.set_goal, once when the env is built: the kicker runs toward -x when
        # it starts (qpos0) on the +x side of the ball.
        kicker_x = model.qpos0[self.agents[0].qpos.start]
        self._kicker_left = bool(kicker_x - model.qpos0[self._ball_q] > 0)
        #: Per environment: whether the keeper has touched the ball this episode.
        self._touched = np.zeros(self.num_envs, dtype=bool)

    def _contact_watch(self) -> tuple[np.ndarray, tuple[tuple[int, int], ...]]:
        # KickAndDefend.get_ball_contacts(keeper): a geom named "ball" against one of agent1.
        # gym_compete asks for the ball as the contact's first geom; MuJoCo puts the ball (a
        # sphere, and the scene's first body) first in every contact with a humanoid's geom,
        # so the order is not checked.
        return self._watch_pair("ball", "agent1")

    def describe(self) -> dict[str, Any]:
        """The gym_compete settings, plus whether the ball's start is drawn."""
        info = super().describe()
        info.update(randomize_ball=self.randomize_ball)
        return info

    # -- episodes ---------------------------------------------------------------------------

    def _reset_envs(self, ids: np.ndarray) -> None:
        """``KickAndDefend._reset``: the scene's noise, the humanoids' xy, then the ball."""
        rng, model, n = self._rng, self.model, len(ids)
        qpos = model.qpos0 + rng.uniform(-0.1, 0.1, (n, model.nq))
        qvel = rng.standard_normal((n, model.nv)) * 0.1
        for seat, agent in enumerate(self.agents):
            qpos[:, agent.qpos.start] = rng.uniform(*self.start_x[seat], n)
            qpos[:, agent.qpos.start + 1] = rng.uniform(*self.start_y, n)
        if self.randomize_ball:
            b, v = self._ball_q, self._ball_v
            qpos[:, b] = rng.uniform(*self.ball_x, n)
            qpos[:, b + 1] = rng.uniform(*self.ball_y, n)
            qpos[:, b + 2] = self.ball_z
            backward = qvel[:, v] < 0
            qvel[backward, v : v + 3] = 0.1
        self._steps[ids] = 0
        self._touched[ids] = False
        self.physics.reset(ids, qpos, qvel)

    def ball(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) the ball's position and (N, 3) its linear velocity."""
        arrays = self.physics.arrays
        b, v = self._ball_q, self._ball_v
        return arrays["qpos"][:, b : b + 3], arrays["qvel"][:, v : v + 3]

    # -- observations -----------------------------------------------------------------------

    def _part(
        self, name: str, seat: int, fields: dict[str, np.ndarray], rows: Any
    ) -> list[np.ndarray]:
        # Humanoid._get_obs_relative, and the kicker's ball and goal parts.
        qpos = fields["qpos"]
        start = self.agents[seat].qpos.start
        own = qpos[:, start : start + 2]
        if name == "self":
            return [
                qpos[:, start + 2 : self.agents[seat].qpos.stop],
                fields["qvel"][:, self.agents[seat].qvel],
            ]
        if name == "opponent":
            other = qpos[:, self.agents[1 - seat].qpos]
            return [other[:, :2] - own, other[:, 2:]]
        ball = qpos[:, self._ball_q : self._ball_q + 3]
        if name == "ball":
            return [ball[:, :2] - own, ball[:, 2:3]]
        if name == "goal":
            return [
                np.stack([GOAL_X - ball[:, 0], GOAL_Y - ball[:, 1], -GOAL_Y - ball[:, 1]], axis=1)
            ]
        return super()._part(name, seat, fields, rows)

    # -- rewards ----------------------------------------------------------------------------

    def _rewards(
        self,
        action0: np.ndarray,
        action1: np.ndarray,
        before: tuple[np.ndarray, np.ndarray] | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        n = self.num_envs
        ball, ball_vel = self.ball()
        qpos = self.physics.arrays["qpos"]
        keeper = qpos[:, self.agents[1].qpos.start : self.agents[1].qpos.start + 3]
        kicker_z, keeper_z = self.height(0), keeper[:, 2]
        self._touched |= self.physics.touching[:, 0]
        timeout = self._steps >= self.max_steps
        past_line = ball[:, 0] > GOAL_X
        goal_scored = past_line & (np.abs(ball[:, 1]) <= GOAL_Y)
        ball_back = (ball_vel[:, 0] < 0) & (np.linalg.norm(ball_vel, axis=1) > 1.0)
        # The agents' own "done": the kicker (Humanoid.after_step) below 0.8 m, the keeper at
        # or below 0.5 m.
        both_down = (kicker_z < 0.8) & (keeper_z <= 0.5)
        # goal_rewards' branches, in its order: the goal, then the keeper's win, then the foul.
        saved = ~goal_scored & (timeout | past_line | ball_back | both_down)
        foul = ~goal_scored & ~saved & (np.abs(GOAL_X - keeper[:, 0]) > 2.5)
        play_on = ~(goal_scored | saved | foul)
        goal = np.zeros((n, 2))
        goal[:, 0] = np.where(goal_scored, 1.0, np.where(saved, -1.0, 0.0))
        bonus = 1.0 + 0.5 * self._touched + 0.5 * (keeper_z > 0.8)
        goal[:, 1] = np.where(goal_scored, -1.0, np.where(saved, bonus, np.where(foul, -1.0, 0.0)))
        dense = np.zeros((n, 2))
        if before is not None:
            ball_to_goal = np.where(play_on, np.abs(ball[:, 0] - GOAL_X), 0.0)
            # HumanoidKicker.after_step.
            forward = 0.25 * (self.mass_center_x(0) - before[0]) / self.model.opt.timestep
            start = self.agents[0].qpos.start
            to_ball = np.hypot(*(qpos[:, start : start + 2] - ball[:, :2]).T)
            dense[:, 0] = (
                (-forward if self._kicker_left else forward)
                + self._move_cost(0, action0)
                - to_ball
                - ball_to_goal
            )
            # HumanoidGoalKeeper.after_step: the survival bonus only at its goal.
            at_goal = (keeper[:, 0] <= GOAL_X + 0.05) & (np.abs(keeper[:, 1]) <= GOAL_Y)
            dense[:, 1] = self._move_cost(1, action1, (keeper_z >= 1.0) & at_goal) + ball_to_goal
        terminated = goal_scored | past_line | ball_back | both_down | foul
        outcome = np.where(goal_scored, WIN_0, np.where(saved, WIN_1, np.where(foul, TIE, ONGOING)))
        return terminated, outcome, goal, dense, timeout
