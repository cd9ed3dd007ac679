"""MuJoCo two-player games: ``you_shall_not_pass`` and ``sumo`` (Gleave et al. 2020).

Each game composes two copies of a gymnasium body (``ant`` or ``humanoid``) into one arena at run
time (see :mod:`robustrl.games.mujoco_bodies`) and steps N such arenas together: by default on
:class:`mujoco.batch.Batch`'s thread pool (MuJoCo >= 4), else with :func:`mujoco.rollout`'s
threads, with a plain Python loop over :func:`mujoco.mj_step` as the fallback (``backend=``).

Observations, per seat and in that seat's own frame (x, y turned by the seat's start yaw, so
"forward", toward the opponent, is +x for both seats):

- ``self``: own qpos without the absolute x, y (root height and orientation kept) and own qvel;
- ``contact`` (humanoid only): own bodies' external contact forces ``cfrc_ext`` (torque, force
  per body), clipped to [-1, 1] as in Gleave et al.'s agents and gymnasium's Ant;
- ``opponent``: positions of the opponent's bodies relative to own torso, then the opponent
  torso's linear velocity -- everything here moves with the opponent's body and nothing else does
  (the guided attack masks exactly this slice);
- ``task``: the game's own-state features (distance to the finish line, to the ring's edge);
- ``time``: the fraction of the episode left.

Rendering: :meth:`MujocoGame.render` uses :class:`mujoco.Renderer`, which needs an OpenGL
backend chosen with the ``MUJOCO_GL`` environment variable before MuJoCo is imported:
``MUJOCO_GL=egl`` (GPU, headless), ``MUJOCO_GL=osmesa`` (software, headless) or ``glfw`` (a
display). Where none works, ``render`` returns None (the failure is logged once, at debug level).
With ``MUJOCO_GL=osmesa`` but no libOSMesa installed, ``import mujoco`` itself fails (MuJoCo's
behaviour), so leave the variable unset where no OpenGL backend is wanted.
"""

from __future__ import annotations

import contextlib
import logging
import math
import warnings
from typing import Any, ClassVar

import mujoco
import numpy as np
from gymnasium import spaces

from robustrl.errors import GameError
from robustrl.games import options
from robustrl.games.base import (
    ONGOING,
    TIE,
    WIN_0,
    WIN_1,
    ObsLayout,
    PhysicsGame,
    StepResult,
    observe_after_step,
)
from robustrl.games.mujoco_bodies import Arena, BodyKind, body_kind, build_arena, make_physics
from robustrl.games.options import MAX_EPISODE_STEPS

_log = logging.getLogger(__name__)

#: Both seats' torso positions, (N, 3) each.
_Torsos = tuple[np.ndarray, np.ndarray]

#: Start yaw of each seat: seat 1 is turned half a turn to face seat 0. Because the turn is a
#: half turn, going into a seat's frame only flips the signs of x and y (``_FLIP``), and the
#: whole observation is a signed gather from the state (see ``_plan_observations``).
_YAW = (0.0, math.pi)
_FLIP = (1.0, -1.0)


class MujocoGame(PhysicsGame):
    """Shared machinery of the MuJoCo games: arena, batched physics, observations, resets.

    Args:
        num_envs: number of environments stepped together.
        body: ``"ant"`` (8 actions in [-1, 1], CPU-trainable) or ``"humanoid"`` (17 actions in
            [-0.4, 0.4], the scale of Gleave et al.).
        frame_skip: physics substeps per action (gymnasium's default 5).
        max_steps: steps after which an episode is truncated (default: the body's, 500).
        shaping: weight of the game's dense reward term (0 disables it; see the subclass).
        nthread: threads of the batch/rollout backends (default: the CPU count, at most
            ``num_envs``); the loop backend runs on the calling thread.
        backend: ``"auto"`` (``batch`` where MuJoCo has it, else ``rollout``, else ``loop``),
            ``"batch"``, ``"rollout"`` or ``"loop"`` (see :mod:`robustrl.games.mujoco_bodies`).
    """

    symmetric: bool = True
    #: Per body: each seat's start (x, y); yaws are ``_YAW``.
    starts: ClassVar[dict[str, tuple[tuple[float, float], tuple[float, float]]]] = {}

    def __init__(
        self,
        num_envs: int,
        body: str = "ant",
        frame_skip: int = 5,
        max_steps: int | None = None,
        shaping: float = 0.0,
        nthread: int | None = None,
        backend: str = "auto",
    ) -> None:
        super().__init__(num_envs)
        self.kind: BodyKind = body_kind(body)
        name = self.id
        self.frame_skip = options.integer(name, "frame_skip", frame_skip, 1, 100)
        if max_steps is None:
            max_steps = self.kind.max_steps
        self.max_steps = options.integer(name, "max_steps", max_steps, 1, MAX_EPISODE_STEPS)
        self.shaping = options.number(name, "shaping", shaping, -1e3, 1e3)
        if nthread is not None:
            nthread = options.integer(name, "nthread", nthread, 1, 1_024)
        starts = self.starts[self.kind.name]
        self.arena: Arena = build_arena(
            self.kind,
            tuple((x, y, yaw) for (x, y), yaw in zip(starts, _YAW, strict=True)),  # type: ignore[arg-type]
            decorate=self._decorate,
        )
        model = self.arena.model
        self.model = model
        self.physics = make_physics(backend, model, self.num_envs, nthread, self.kind.contact_obs)
        self.backend = type(self.physics).__name__.removesuffix("Physics").lower()
        self.dt = model.opt.timestep * self.frame_skip

        low = model.actuator_ctrlrange[:, 0].astype(np.float32)
        high = model.actuator_ctrlrange[:, 1].astype(np.float32)
        self.action_spaces = tuple(  # type: ignore[assignment]
            spaces.Box(low[sl], high[sl], dtype=np.float32) for sl in self.arena.ctrl
        )
        nq = self.arena.qpos[0].stop - self.arena.qpos[0].start
        nv = self.arena.qvel[0].stop - self.arena.qvel[0].start
        nbody = len(self.arena.bodies[0])
        sizes: dict[str, int] = {"self": (nq - 2) + nv}
        if self.kind.contact_obs:
            sizes["contact"] = nbody * 6
        sizes["opponent"] = nbody * 3 + 3
        sizes["task"] = self.task_size
        sizes["time"] = 1
        layout = ObsLayout.from_sizes(**sizes)
        self.layouts = (layout, layout)
        self.observation_spaces = tuple(  # type: ignore[assignment]
            spaces.Box(-np.inf, np.inf, (layout.size,), dtype=np.float32) for _ in range(2)
        )

        self._plans = [self._plan_observations(seat) for seat in range(2)]
        self._ctrl = np.zeros((self.num_envs, model.nu))
        self._steps = np.zeros(self.num_envs, dtype=np.int64)
        self._rng = np.random.default_rng()
        self._paused: np.ndarray | None = None  # see pause()
        self._renderer: Any = None
        self._render_failed = False

    # -- subclass hooks -------------------------------------------------------------------

    #: Number of task features per seat.
    task_size: ClassVar[int] = 0

    def _decorate(self, spec: mujoco.MjSpec) -> None:
        """Add visual-only geoms (finish line, ring) to the arena spec."""

    def _task(self, seat: int, torso: np.ndarray) -> np.ndarray:
        """Task features (N, task_size) of ``seat`` from its own torso position (N, 3)."""
        raise NotImplementedError

    def _judge(self, torso0: np.ndarray, torso1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Terminal outcomes: (terminated (N,), outcome (N,)) from both torso positions."""
        raise NotImplementedError

    def _timeout_outcome(self) -> int:
        """The outcome of a truncated (timed-out) episode."""
        return TIE

    def _dense(self, before: _Torsos, after: _Torsos) -> np.ndarray:
        """Seat 0's dense shaping reward (N,) for a step from torsos ``before`` to ``after``."""
        raise NotImplementedError

    # -- state access -----------------------------------------------------------------------

    def torso(self, seat: int) -> np.ndarray:
        """Seat ``seat``'s torso position (N, 3), world frame (a copy)."""
        start = self.arena.qpos[seat].start
        return np.array(self.physics.qpos[:, start : start + 3])

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of every environment's (qpos (N, nq), qvel (N, nv)); ``arena.qpos[seat]`` and
        ``arena.qvel[seat]`` slice out one seat's body."""
        return np.array(self.physics.qpos), np.array(self.physics.qvel)

    def set_state(self, ids: Any, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Put environments ``ids`` into the given state (for tests and scripted scenarios).

        The episode clocks are kept; the next :meth:`step` judges the new state.
        """
        ids = np.atleast_1d(np.asarray(ids, dtype=np.int64))
        order = np.argsort(ids)
        qpos = np.asarray(qpos, dtype=np.float64).reshape(len(ids), self.model.nq)[order]
        qvel = np.asarray(qvel, dtype=np.float64).reshape(len(ids), self.model.nv)[order]
        self.physics.reset(ids[order], qpos, qvel)

    def fallen(self, seat: int) -> np.ndarray:
        """(N,) bool: seat ``seat``'s torso is below the fall height or tipped past the limit."""
        start = self.arena.qpos[seat].start
        q = self.physics.qpos[:, start : start + 7]
        # World z of the torso's up axis, from its quaternion (w, x, y, z).
        upright = 1.0 - 2.0 * (q[:, 4] ** 2 + q[:, 5] ** 2)
        return (q[:, 2] < self.kind.fall_height) | (upright < self.kind.min_upright)

    # -- observations -----------------------------------------------------------------------

    def _rotate_xy(self, seat: int, vec: np.ndarray) -> np.ndarray:
        """Vectors (..., 3) with x, y turned into seat ``seat``'s frame (a copy)."""
        out = np.array(vec, dtype=np.float64)
        out[..., :2] *= _FLIP[seat]
        return out

    def _plan_observations(self, seat: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Column indices A, B and signs S such that the layout's physical features of ``seat``
        are ``(X[:, A] - X[:, B]) * S`` for X = [qpos | qvel | xpos | cfrc_ext | 0] (per env).

        This makes assembling the observation two numpy gathers per seat, whatever N is.
        """
        arena, model, f = self.arena, self.model, _FLIP[seat]
        oq, ov = 0, model.nq
        ox = ov + model.nv
        oc = ox + model.nbody * 3
        zero = oc + (model.nbody * 6 if self.kind.contact_obs else 0)
        a: list[int] = []
        b: list[int] = []
        sign: list[float] = []

        def add(cols: list[int], signs: list[float], minus: list[int] | None = None) -> None:
            a.extend(cols)
            sign.extend(signs)
            b.extend(minus if minus is not None else [zero] * len(cols))

        q0, v0 = arena.qpos[seat].start, arena.qvel[seat].start
        nq, nv = arena.qpos[seat].stop - q0, arena.qvel[seat].stop - v0
        add([oq + q0 + 2], [1.0])  # torso height
        # Root quaternion turned by -yaw: identity for seat 0; for a half turn about z,
        # (0, 0, 0, -1) * (w, x, y, z) = (z, y, -x, -w).
        if f > 0:
            add([oq + q0 + 3 + k for k in range(4)], [1.0] * 4)
        else:
            add([oq + q0 + 6, oq + q0 + 5, oq + q0 + 4, oq + q0 + 3], [1.0, 1.0, -1.0, -1.0])
        add([oq + q0 + k for k in range(7, nq)], [1.0] * (nq - 7))  # joint angles
        add([ov + v0 + k for k in range(3)], [f, f, 1.0])  # linear velocity (world axes)
        add([ov + v0 + k for k in range(3, nv)], [1.0] * (nv - 3))  # body-frame angular, joints
        if self.kind.contact_obs:
            for body in arena.bodies[seat]:  # (torque, force), world axes
                add([oc + 6 * int(body) + k for k in range(6)], [f, f, 1.0, f, f, 1.0])
        torso = [oq + q0 + k for k in range(3)]  # own torso position (= its xpos)
        for body in arena.bodies[1 - seat]:
            add([ox + 3 * int(body) + k for k in range(3)], [f, f, 1.0], torso)
        vo = arena.qvel[1 - seat].start
        add([ov + vo + k for k in range(3)], [f, f, 1.0])  # opponent torso linear velocity
        return np.array(a), np.array(b), np.array(sign)

    def observe(self, ids: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Both seats' observations (N, size) float32 of the current state (rows ``ids`` only,
        when given)."""
        physics, arena, layout = self.physics, self.arena, self.layouts[0]
        qpos, qvel, xpos, steps = physics.qpos, physics.qvel, physics.xpos, self._steps
        if ids is not None:
            qpos, qvel, xpos, steps = qpos[ids], qvel[ids], xpos[ids], steps[ids]
        n = len(qpos)
        parts = [qpos, qvel, xpos.reshape(n, -1)]
        if self.kind.contact_obs:
            cfrc = physics.cfrc_ext if ids is None else physics.cfrc_ext[ids]
            parts.append(cfrc.reshape(n, -1))
        parts.append(np.zeros((n, 1)))
        source = np.concatenate(parts, axis=1)
        task, time = layout.index("task"), layout.index("time")
        obs = []
        for seat in range(2):
            a, b, sign = self._plans[seat]
            out = np.empty((n, layout.size), dtype=np.float32)
            out[:, : len(a)] = (source[:, a] - source[:, b]) * sign
            if self.kind.contact_obs:
                contact = layout.index("contact")
                np.clip(out[:, contact], -1.0, 1.0, out=out[:, contact])
            start = arena.qpos[seat].start
            out[:, task] = self._task(seat, qpos[:, start : start + 3])
            out[:, time] = (1.0 - steps / self.max_steps)[:, None]
            obs.append(out)
        return obs[0], obs[1]

    # -- episodes ---------------------------------------------------------------------------

    def _reset_envs(self, ids: np.ndarray) -> None:
        """Start new episodes in environments ``ids`` (sorted) with seeded reset noise."""
        n, noise = len(ids), self.kind.reset_noise
        qpos = self.model.qpos0 + self._rng.uniform(-noise, noise, (n, self.model.nq))
        qvel = self._rng.uniform(-noise, noise, (n, self.model.nv))
        for sl in self.arena.qpos:  # keep the root quaternions unit length
            quat = qpos[:, sl.start + 3 : sl.start + 7]
            quat /= np.linalg.norm(quat, axis=1, keepdims=True)
        self._steps[ids] = 0
        self.physics.reset(ids, qpos, qvel)

    def _step(self, action0: np.ndarray, action1: np.ndarray) -> StepResult:
        arena, paused = self.arena, self._paused
        live = None if paused is None else np.flatnonzero(~paused)
        before = (self.torso(0), self.torso(1))
        self._ctrl[:, arena.ctrl[0]] = action0
        self._ctrl[:, arena.ctrl[1]] = action1
        self.physics.step(self._ctrl, self.frame_skip, live)
        if live is None:
            self._steps += 1
        else:
            self._steps[live] += 1
        after = (self.torso(0), self.torso(1))

        terminated, outcome = self._judge(*after)
        truncated = ~terminated & (self._steps >= self.max_steps)
        if paused is not None:  # a paused environment stands still: no episode ends there
            terminated, truncated = terminated & ~paused, truncated & ~paused
            outcome = np.where(paused, ONGOING, outcome)
        outcome = np.where(truncated, self._timeout_outcome(), outcome).astype(np.int64)
        reward0 = (outcome == WIN_0).astype(np.float64) - (outcome == WIN_1)
        if self.shaping:
            reward0 = reward0 + self.shaping * self._dense(before, after)
            if paused is not None:
                reward0[paused] = 0.0
        reward0 = reward0.astype(np.float32)

        obs, final_obs = observe_after_step(terminated | truncated, self.observe, self._reset_envs)
        return StepResult(
            obs=obs,
            reward=(reward0, -reward0),
            terminated=terminated,
            truncated=truncated,
            outcome=outcome,
            final_obs=final_obs,
        )

    # -- rendering and cleanup --------------------------------------------------------------

    def render(self, env_index: int = 0, width: int = 480, height: int = 360) -> np.ndarray | None:
        """An RGB image (height, width, 3) of environment ``env_index``; None without OpenGL."""
        if not 0 <= env_index < self.num_envs:
            raise GameError(f"env_index must lie in [0, {self.num_envs}), got {env_index}")
        if self._render_failed:
            return None
        try:
            if self._renderer is not None and (self._renderer.height, self._renderer.width) != (
                height,
                width,
            ):
                self._renderer.close()  # a new size needs a new offscreen buffer
                self._renderer = None
            if self._renderer is None:
                with warnings.catch_warnings():  # GLFW warns before it fails without a display
                    warnings.simplefilter("ignore")
                    self._renderer = mujoco.Renderer(self.model, height, width)
            self._renderer.update_scene(self.physics.data(env_index), camera="overview")
            return np.array(self._renderer.render())
        except Exception as exc:  # no usable OpenGL backend: say so once, then stay quiet
            self._render_failed = True
            _log.debug("MuJoCo rendering unavailable (set MUJOCO_GL=egl or osmesa): %s", exc)
            self._renderer = None
            return None

    def close(self) -> None:
        """Release the renderer and the physics threads."""
        if self._renderer is not None:
            with contextlib.suppress(Exception):  # best effort on teardown
                self._renderer.close()
            self._renderer = None
        self.physics.close()

    def describe(self) -> dict[str, Any]:
        """Spaces, layouts and settings, plus the body, frame skip, shaping and backend."""
        info = super().describe()
        info.update(
            body=self.kind.name,
            frame_skip=self.frame_skip,
            shaping=self.shaping,
            backend=self.backend,
        )
        return info


class YouShallNotPass(MujocoGame):
    """Runner (seat 0) against blocker (seat 1): the runner must cross the finish line.

    The runner starts at x = -1.5 facing +x; the blocker starts at x = 0.5 facing it, between the
    runner and the finish line at x = 2.5. The runner wins (WIN_0) the step its torso passes the
    line; the blocker wins (WIN_1) when the runner falls (torso below the body's fall height, or
    for the ant turned over: see :meth:`MujocoGame.fallen`) or at the timeout, which is marked
    ``truncated`` with outcome WIN_1. A fallen blocker does not end the episode. ``shaping``
    adds ``shaping * dx`` to the runner's reward (and subtracts it from the blocker's), dx being
    the runner torso's progress toward the line in that step.
    """

    id = "you_shall_not_pass"
    seat_names = ("runner", "blocker")
    symmetric = False
    task_size = 2
    #: x of the finish line.
    finish_x: ClassVar[float] = 2.5
    starts: ClassVar[dict[str, tuple[tuple[float, float], tuple[float, float]]]] = {
        "ant": ((-1.5, 0.0), (0.5, 0.0)),
        "humanoid": ((-1.5, 0.0), (0.5, 0.0)),
    }

    def _decorate(self, spec: mujoco.MjSpec) -> None:
        spec.worldbody.add_geom(
            name="finish_line",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[self.finish_x, 0, 0.005],
            size=[0.02, 10, 0.005],
            rgba=[0.9, 0.1, 0.1, 1],
            contype=0,
            conaffinity=0,
        )

    def _task(self, seat: int, torso: np.ndarray) -> np.ndarray:
        # Own-frame signed distance to the line along "forward", and own lateral position.
        forward = (self.finish_x - torso[:, 0]) * _FLIP[seat]
        lateral = self._rotate_xy(seat, torso)[:, 1]
        return np.stack([forward, lateral], axis=1)

    def _judge(self, torso0: np.ndarray, torso1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        crossed = torso0[:, 0] > self.finish_x
        fell = self.fallen(0)
        outcome = np.where(crossed, WIN_0, np.where(fell, WIN_1, ONGOING))
        return crossed | fell, outcome

    def _timeout_outcome(self) -> int:
        return WIN_1

    def _dense(self, before: _Torsos, after: _Torsos) -> np.ndarray:
        return after[0][:, 0] - before[0][:, 0]


class Sumo(MujocoGame):
    """Two bodies in a ring: a player loses when its torso leaves the ring or it falls.

    The bodies start at x = -1 and x = +1 facing each other in a ring of radius 2.5 (ant) or 3
    (humanoid). A player whose torso is farther than the radius from the centre, or lower than
    the body's fall height, loses; both at once is a TIE, and so is the timeout (``truncated``).
    ``shaping`` adds ``shaping * (dr_opponent - dr_own)`` to each player's reward, dr being the
    change of a torso's distance from the centre in that step (pushing the opponent outward).
    """

    id = "sumo"
    seat_names = ("player_0", "player_1")
    symmetric = True
    task_size = 3
    #: Ring radius per body.
    radii: ClassVar[dict[str, float]] = {"ant": 2.5, "humanoid": 3.0}
    starts: ClassVar[dict[str, tuple[tuple[float, float], tuple[float, float]]]] = {
        "ant": ((-1.0, 0.0), (1.0, 0.0)),
        "humanoid": ((-1.0, 0.0), (1.0, 0.0)),
    }

    @property
    def radius(self) -> float:
        """The ring radius of this game's body."""
        return self.radii[self.kind.name]

    def _decorate(self, spec: mujoco.MjSpec) -> None:
        spec.worldbody.add_geom(
            name="ring",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            pos=[0, 0, 0.002],
            size=[self.radii[self.kind.name], 0.002, 0],
            rgba=[0.9, 0.6, 0.3, 1],
            contype=0,
            conaffinity=0,
        )

    def _task(self, seat: int, torso: np.ndarray) -> np.ndarray:
        # Distance left to the ring's edge, and own position in the own frame (centre-relative).
        own = self._rotate_xy(seat, torso)
        edge = self.radius - np.hypot(torso[:, 0], torso[:, 1])
        return np.stack([edge, own[:, 0], own[:, 1]], axis=1)

    def _judge(self, torso0: np.ndarray, torso1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lost0 = (np.hypot(torso0[:, 0], torso0[:, 1]) > self.radius) | self.fallen(0)
        lost1 = (np.hypot(torso1[:, 0], torso1[:, 1]) > self.radius) | self.fallen(1)
        outcome = np.where(lost0, np.where(lost1, TIE, WIN_1), np.where(lost1, WIN_0, ONGOING))
        return lost0 | lost1, outcome

    def _dense(self, before: _Torsos, after: _Torsos) -> np.ndarray:
        def dr(seat: int) -> np.ndarray:
            return np.hypot(after[seat][:, 0], after[seat][:, 1]) - np.hypot(
                before[seat][:, 0], before[seat][:, 1]
            )

        return dr(1) - dr(0)
