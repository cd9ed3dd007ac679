"""gym_compete's Sumo games (``sumo-humans-v0``, ``sumo-ants-v0``), built from the user's clone.

Two fighters on a round arena (a cylinder 0.5 m high): an episode ends when one of them falls
or leaves the arena, and the other wins only if the two have touched during the episode. The
scenes are the clone's ``world_body_arena.humanoid_body.humanoid_body.xml`` and
``world_body_arena.ant_body.ant_body.xml``, with the zoo's training-time physics restored as in
:mod:`robustrl.games.gym_compete` (MuJoCo 1.31 inertias, ``cfrc_ext`` after every step).

Everything below is read from gym_compete's ``SumoEnv`` (``new_envs/sumo.py``), its fighters
(``agents/humanoid_fighter.py``, ``agents/ant_fighter.py``) and their registration:

- **Arena**: every episode draws its radius R uniformly in [``min_radius``, ``max_radius``]
  (humans 1.5 to 3.5 m, ants 2.5 to 4.5 m; gym_compete's ``current_max_radius`` is
  ``max_radius`` when no curriculum ``version`` is passed, as in the zoo's evaluation) and sets
  it into the arena geom. Each environment has its own copy of the model for that, since the
  environments step in parallel threads.
- **Starts**: qpos0 + U(-0.1, 0.1), qvel N(0, 0.1) (``MultiAgentScene.reset_model``), then
  ``SumoEnv._reset_agents``: with g = 0.3 + ``min_radius`` / 2, agent 0 at x ~ U(-R + g, -0.3),
  agent 1 at x ~ U(0.3, R - g), each at y ~ U(-sqrt(R^2 - x^2) + g, sqrt(R^2 - x^2) - g).
- **Observation** (the fighter's ``_get_obs`` and SumoEnv's four extras): own qpos and qvel
  (``self``); the humanoids' ``cinert``, ``cvel``, ``actuator`` (qfrc_actuator) parts; own
  ``cfrc_ext`` clipped to [-1, 1] (``contact``); the rest of qpos, which is the other fighter's,
  and the other's xy relative to one's own (``opponent``, the guided attack's mask M); one's
  torso orientation matrix (``orientation``, 9); then R, one's own distance to the edge
  (R - |xy|), the other's, and the steps left in the episode (``arena``). Humans 395 values,
  ants 137.
- **Outcome** (``SumoEnv.goal_rewards``): a fighter has fallen when its torso is at or below
  0.5 m above the arena (ants 0.3 m), and is out when its torso's xy is farther than R from the
  centre. When one or both fall the episode ends: a fallen fighter loses GOAL_REWARD, the other
  (standing) one wins (+GOAL_REWARD) if the fighters have touched at some step of the episode
  (a contact between a geom of each with ``dist < 0``, read after every action) and it is a tie
  otherwise; both fallen is a tie in which both lose. Else the same for fighters out of the
  arena. The timeout (500 steps) is a tie in which both lose GOAL_REWARD.
- **Dense reward** (the fighter's ``after_step``): minus the distance of the torso's xy from the
  centre, less 0.1 |a|^2 and min(0.5e-6 |cfrc_ext|^2, 10), plus 5 while the torso is at least
  1 m above the arena (ants 0.28 m), else -5.

Rewards are ``sparse * goal + shaping * dense`` (annealed with ``anneal_steps``), ``goal`` in
units of GOAL_REWARD, as in the other gym_compete games.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from robustrl.errors import GameError
from robustrl.games import options
from robustrl.games.base import ONGOING, TIE, WIN_0, WIN_1
from robustrl.games.gym_compete import GymCompeteGame, _Physics


def uniform(rng: np.random.Generator, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """``low + (high - low) * U[0, 1)`` elementwise: numpy's legacy ``uniform``, which
    gym_compete draws with and which (unlike ``Generator.uniform``) is defined for
    ``low > high`` too."""
    low, high = np.broadcast_arrays(np.asarray(low, float), np.asarray(high, float))
    return low + (high - low) * rng.random(low.shape)


class _Sumo(GymCompeteGame):
    """Shared machinery of the two sumo games (see the module docstring)."""

    seat_names = ("agent0", "agent1")
    # Both seats play the same role (one zoo fighter plays either), in the world's frame.
    symmetric = True
    per_env_models = True
    physics_fields = (*_Physics.FIELDS, "xmat")
    _READS: ClassVar[dict[str, str]] = {**GymCompeteGame._READS, "orientation": "xmat"}
    #: ``SumoEnv._is_fallen``: fallen at or below this height above the arena.
    fall_height: ClassVar[float] = 0.5
    #: The fighter's ``after_step``: the survival bonus is +5 at or above this height above
    #: the arena, else -5.
    stand_height: ClassVar[float] = 1.0
    #: The registration's ``min_radius`` and ``max_radius``.
    radius_range: ClassVar[tuple[float, float]] = (1.5, 3.5)

    def __init__(
        self,
        num_envs: int = 1,
        min_radius: float | None = None,
        max_radius: float | None = None,
        **kwargs: Any,
    ) -> None:
        low, high = self.radius_range
        self._radius_kwargs = (
            low if min_radius is None else min_radius,
            high if max_radius is None else max_radius,
        )
        super().__init__(num_envs, **kwargs)

    def _prepare(self) -> None:
        model, name = self.model, self.id
        try:
            self.arena_geom = model.geom("arena").id
        except KeyError:
            raise GameError(f"{name}: the scene {self.scene_path} has no geom 'arena'") from None
        self.arena_height = 2.0 * float(model.geom_size[self.arena_geom, 1])
        scene_radius = float(model.geom_size[self.arena_geom, 0])
        # The radius never exceeds the scene's own: its bounding volumes (the world body's
        # collision tree) are compiled for that size, and a smaller arena stays inside them.
        self.min_radius = options.number(
            name, "min_radius", self._radius_kwargs[0], 1.0, scene_radius
        )
        self.max_radius = options.number(
            name, "max_radius", self._radius_kwargs[1], self.min_radius, scene_radius
        )
        #: Per environment: this episode's arena radius, and whether the fighters touched.
        self.radius = np.full(self.num_envs, self.max_radius)
        self._touched = np.zeros(self.num_envs, dtype=bool)

    def _contact_watch(self) -> tuple[np.ndarray, tuple[tuple[int, int], ...]]:
        # SumoEnv.get_agent_contacts: by geom name, a geom of agent0 against one of agent1.
        return self._watch_pair("agent0", "agent1")

    def describe(self) -> dict[str, Any]:
        """The gym_compete settings, plus the arena's radius range."""
        info = super().describe()
        info.update(min_radius=self.min_radius, max_radius=self.max_radius)
        return info

    # -- the arena ------------------------------------------------------------------------

    def _set_radius(self, ids: np.ndarray, radius: np.ndarray) -> None:
        """``SumoEnv._set_geom_radius`` in environments ``ids``' own models. The geom's
        bounding sphere and box follow, as the compiler would set them for that radius."""
        g, half = self.arena_geom, self.model.geom_size[self.arena_geom, 1]
        for index, r in zip(ids, radius, strict=True):
            model = self.physics.models[int(index)]
            model.geom_size[g, 0] = r
            model.geom_rbound[g] = np.hypot(r, half)
            model.geom_aabb[g, 3:5] = r
        self.radius[ids] = radius

    def _reset_envs(self, ids: np.ndarray) -> None:
        """``SumoEnv._reset``: the radius, the scene's noise, then the fighters' xy."""
        rng, model, n = self._rng, self.model, len(ids)
        radius = uniform(rng, np.full(n, self.min_radius), np.full(n, self.max_radius))
        self._set_radius(ids, radius)
        qpos = model.qpos0 + rng.uniform(-0.1, 0.1, (n, model.nq))
        qvel = rng.standard_normal((n, model.nv)) * 0.1
        gap = 0.3 + self.min_radius / 2.0
        for seat, agent in enumerate(self.agents):
            if seat == 0:
                x = uniform(rng, -radius + gap, np.full(n, -0.3))
            else:
                x = uniform(rng, np.full(n, 0.3), radius - gap)
            y_lim = np.sqrt(radius**2 - x**2)
            y = uniform(rng, -y_lim + gap, y_lim - gap)
            qpos[:, agent.qpos.start] = x
            qpos[:, agent.qpos.start + 1] = y
        self._steps[ids] = 0
        self._touched[ids] = False
        self.physics.reset(ids, qpos, qvel)

    def _xy(self, seat: int) -> np.ndarray:
        start = self.agents[seat].qpos.start
        return np.asarray(self.physics.arrays["qpos"][:, start : start + 2])

    # -- observations -----------------------------------------------------------------------

    def _part(
        self, name: str, seat: int, fields: dict[str, np.ndarray], rows: Any
    ) -> list[np.ndarray]:
        agent = self.agents[seat]
        qpos = fields["qpos"]
        if name == "opponent":
            # get_other_qpos (all qpos not this fighter's: the other fighter's), and the
            # other's xy relative to one's own (the first two of those values).
            own = qpos[:, agent.qpos.start : agent.qpos.start + 2]
            other = qpos[:, agent.other_qpos]
            return [other, other[:, :2] - own]
        if name == "orientation":
            return [fields[name][:, agent.torso]]
        if name == "arena":
            other = self.agents[1 - seat].qpos.start
            radius = self.radius[rows]
            mine = radius - np.hypot(qpos[:, agent.qpos.start], qpos[:, agent.qpos.start + 1])
            theirs = radius - np.hypot(qpos[:, other], qpos[:, other + 1])
            left = (self.max_steps - self._steps[rows]).astype(np.float64)
            return [np.stack([radius, mine, theirs, left], axis=1)]
        return super()._part(name, seat, fields, rows)

    # -- rewards ----------------------------------------------------------------------------

    def _rewards(
        self,
        action0: np.ndarray,
        action1: np.ndarray,
        before: tuple[np.ndarray, np.ndarray] | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        n = self.num_envs
        above = np.stack([self.height(0), self.height(1)], axis=1) - self.arena_height
        xy = np.stack([self._xy(0), self._xy(1)], axis=1)  # (N, 2 seats, 2)
        distance = np.hypot(xy[..., 0], xy[..., 1])  # (N, 2)
        dense = np.zeros((n, 2))
        if before is not None:
            # The fighters' after_step (their before_step does nothing).
            for seat, action in enumerate((action0, action1)):
                standing = above[:, seat] >= self.stand_height
                dense[:, seat] = self._move_cost(seat, action, standing) - distance[:, seat]
        # SumoEnv.goal_rewards: the contact flag first (a touch in the last step counts), then
        # falls, which take precedence over leaving the arena, then the timeout.
        self._touched |= self.physics.touching[:, 0]
        fallen = above <= self.fall_height
        out = distance > self.radius[:, None]
        any_fallen = fallen.any(axis=1)
        ended = any_fallen | out.any(axis=1)
        loser = np.where(any_fallen[:, None], fallen, out)
        winner = ended[:, None] & ~loser & self._touched[:, None]
        timeout = self._steps >= self.max_steps
        goal = np.where(
            ended[:, None], np.where(loser, -1.0, np.where(winner, 1.0, 0.0)),
            np.where(timeout[:, None], -1.0, 0.0),
        )  # fmt: skip
        # The fighters' own "done" (humans at 0.5 m above the arena, ants 0.28 m) implies
        # fallen, so "every agent done" ends nothing more.
        outcome = np.where(
            winner[:, 0], WIN_0,
            np.where(winner[:, 1], WIN_1, np.where(ended | timeout, TIE, ONGOING)),
        )  # fmt: skip
        return ended, outcome, goal, dense, timeout


class SumoHumans(_Sumo):
    """gym_compete's ``sumo-humans-v0``: two humanoid fighters (``humanoid_fighter``).

    Seat i is gym_compete's agent i; 17 motors in [-0.4, 0.4] each; 395 observation values
    (own qpos 24 and qvel 23, ``cinert`` 13 x 10, ``cvel`` 13 x 6, ``qfrc_actuator`` 23,
    clipped ``cfrc_ext`` 13 x 6, the opponent's qpos 24 and relative xy 2, the torso's
    orientation 9, the arena's 4). Arena radius 1.5 to 3.5 m; see the module docstring.
    """

    id = "gym_compete/sumo_humans"
    scene = "world_body_arena.humanoid_body.humanoid_body.xml"
    features = (
        "self", "cinert", "cvel", "actuator", "contact", "opponent", "orientation", "arena",
    )  # fmt: skip


class SumoAnts(_Sumo):
    """gym_compete's ``sumo-ants-v0``: two ant fighters (``ant_fighter``).

    Seat i is gym_compete's agent i; 8 motors in [-1, 1] each; 137 observation values (own
    qpos 15 and qvel 14, clipped ``cfrc_ext`` 13 x 6, the opponent's qpos 15 and relative xy
    2, the torso's orientation 9, the arena's 4). An ant has fallen at or below 0.3 m above the
    arena and stands (survival bonus) from 0.28 m; arena radius 2.5 to 4.5 m; the scene steps
    0.003 s (RK4), 5 steps per action. See the module docstring.
    """

    id = "gym_compete/sumo_ants"
    scene = "world_body_arena.ant_body.ant_body.xml"
    features = ("self", "contact", "opponent", "orientation", "arena")
    fall_height: ClassVar[float] = 0.3
    stand_height: ClassVar[float] = 0.28
    radius_range: ClassVar[tuple[float, float]] = (2.5, 4.5)
