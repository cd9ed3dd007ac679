"""The games of gym_compete (Bansal et al. 2018), built at run time from the user's clone.

The OpenAI "agent zoo" (openai/multiagent-competition) was trained in gym_compete on MuJoCo 1.31
with mujoco-py. Its repository carries no license, so robustrl ships none of its files: a game is
built from the user's own clone, named by the game kwarg ``source: PATH`` or, by default, by
the source that ``robustrl zoo import gym-compete PATH`` registered
(:func:`robustrl.userdata.source_record`).

``gym_compete/you_shall_not_pass``: seat 0 is gym_compete's agent 0, the blocker
(``humanoid_blocker``, starting at x = -1), seat 1 its agent 1, the runner (``humanoid``, at
x = +1, running toward the goal line at x = -4). The scene is the clone's own
``world_body.humanoid_body.humanoid_body.xml``, the file gym_compete's registration loads.

``gym_compete/run_to_goal_humans`` (``run-to-goal-humans-v0``) is built from the same scene:
two runners, agent i at seat i, each racing to the far goal line (:class:`RunToGoalHumans`).
``gym_compete/run_to_goal_ants`` (``run-to-goal-ants-v0``) is the same race for two ants, from
the clone's ``world_body.ant_body.ant_body.xml``, with gym_compete's ``Ant`` observations and
rewards (:class:`RunToGoalAnts`). The Sumo games and Kick and Defend are built on this module's
machinery in :mod:`robustrl.games.gym_compete_sumo` and :mod:`robustrl.games.gym_compete_kick`.

Two things change between MuJoCo 1.31 and the MuJoCo robustrl runs, and both enter the zoo's
observations, so the scene is rebuilt with them restored (``physics: faithful``, the default):

- Inertia: MuJoCo >= 2.1.2 computes a capsule's mass and inertia exactly; 1.31 treated a
  capsule of radius r and cylinder length L as a solid cylinder of length L + r. The humanoid
  weighs 39.65 kg with 1.31's rule and 42.12 kg with the exact one, and masses enter the
  observation through ``cinert``, where the zoo's normalizer has its standard deviation at its
  0.1 floor: the zoo runner falls in every episode with modern inertias. Each body gets an
  explicit inertial (mass, centre of mass, full inertia about it) computed with 1.31's rule
  from the geoms the body file gives it (:func:`inertia_131`).
- ``cfrc_ext``: MuJoCo 1.31 computed the bodies' external contact forces in every forward pass;
  MuJoCo >= 2 only when a sensor needs them, and they are zero otherwise. They are filled by
  :func:`mujoco.mj_rnePostConstraint` after every step (as gymnasium does).

Observations (per seat, exactly gym_compete's ``Humanoid._get_obs``, 380 values): own qpos (24),
own qvel (23), own bodies' ``cinert`` (13 x 10), ``cvel`` (13 x 6), own ``qfrc_actuator`` (23),
own ``cfrc_ext`` clipped to [-1, 1] (13 x 6), and the rest of qpos (the opponent's, 24). The
layout names them ``self`` (qpos and qvel), ``cinert``, ``cvel``, ``actuator``, ``contact`` and
``opponent``; the guided attack's mask M is ``opponent``, the only slice that is the opponent's
body and nothing else. Actions: the 17 motors of each humanoid in [-0.4, 0.4]; 5 physics steps
of 0.003 s per action (RK4, PGS, up to 1000 iterations: the scene's own options); episodes of
500 steps. ``physics: fast`` swaps RK4 for MuJoCo's semi-implicit Euler, about 3.2x faster; the
zoo, trained on RK4, plays measurably worse there (docs/experiments/zoo-fidelity.md).

Outcomes (gym_compete's ``HumansBlockingEnv.goal_rewards``): the runner wins (WIN_1) the step
the centre of mass of its body passes the goal line; the blocker wins (WIN_0) when the runner's
torso is at or below 0.3 m (fallen), and at the timeout (``truncated``, outcome WIN_0). There
are no ties. Rewards: ``sparse * goal + shaping * dense`` where ``goal`` is gym_compete's
sparse reward divided by 1000 (runner +1 at a touchdown, -1 at any other end; blocker -1 at a
touchdown, +1 when the runner falls while the blocker stands) and ``dense`` its ``reward_move``
(forward progress, control and contact costs, survival bonus, distance to the goal; the
blocker's includes the runner's distance to the goal). With ``anneal_steps > 0`` the dense term
is annealed as in Gleave et al. 2020's reward wrapper: over this game's first ``anneal_steps``
env-steps the weight c falls linearly from 1 to 0 and the reward is
``(1 - c) * goal + c * shaping * dense``. The defaults (``shaping: 0``) give the sparse outcome
reward alone; Gleave et al. and Wu et al. trained with dense 0.1 and sparse 0.01 on
gym_compete's scale, which is ``shaping: 0.01`` here.
"""

from __future__ import annotations

import copy
import math
import os
import re
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import mujoco
import numpy as np
from gymnasium import spaces

from robustrl.errors import ArtifactError, GameError, InputFileError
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
from robustrl.games.options import MAX_EPISODE_STEPS
from robustrl.games.scene_xml import check_scene, read_xml
from robustrl.storage import read_json
from robustrl.userdata import source_record

#: Where the scenes live inside a clone of openai/multiagent-competition.
ASSETS = Path("gym-compete", "gym_compete", "new_envs", "assets")
#: The name under which ``robustrl zoo import gym-compete`` registers the clone.
SOURCE_NAME = "gym_compete"
#: Physics profiles: ``faithful`` keeps the scene's own options; ``fast`` integrates with
#: MuJoCo's semi-implicit Euler instead of the scenes' RK4 (one force evaluation per step, not
#: four; its fidelity is measured beside the faithful one in docs/experiments/zoo-fidelity.md).
PHYSICS_PROFILES: tuple[str, ...] = ("faithful", "fast")
#: Inertia rules: MuJoCo 1.31's (the zoo's training physics) or the exact one of MuJoCo >= 2.1.2.
INERTIA_RULES: tuple[str, ...] = ("mujoco131", "exact")
#: gym_compete's sparse reward magnitude (``GOAL_REWARD``).
GOAL_REWARD = 1000.0
#: qpos width of MuJoCo's joint types (free, ball, slide, hinge), as gym_compete's Agent has it.
_JNT_NPOS = {0: 7, 1: 4, 2: 1, 3: 1}
_JNT_NDOF = {0: 6, 1: 3, 2: 1, 3: 1}


def resolve_source(game: str, source: Any) -> Path:
    """The clone a game is built from: ``source`` when given, else the registered source.

    Raises GameError (exit 2) naming what to do when neither exists.
    """
    if source is not None:
        if not isinstance(source, (str, os.PathLike)) or not str(source):
            raise GameError(f"{game}: source must be the path of a clone, got {source!r}")
        path = Path(source).expanduser()
        if not path.is_dir():
            raise GameError(f"{game}: source {str(path)!r} is not a directory")
        return path
    record = source_record(SOURCE_NAME)
    if not record.is_file():
        raise GameError(
            f"{game}: no clone of openai/multiagent-competition is registered: run "
            "'robustrl zoo import gym-compete PATH' with the path of your clone, or give the "
            "game kwarg source: PATH"
        )
    try:
        data = read_json(record, "source record")
        path = Path(data["path"])
    except (ArtifactError, KeyError, TypeError) as exc:
        raise GameError(
            f"{game}: the source record {record} is unreadable ({exc}); run "
            "'robustrl zoo import gym-compete PATH' again"
        ) from None
    if not path.is_dir():
        raise GameError(
            f"{game}: the registered clone {str(path)!r} (from {record}) is gone; run "
            "'robustrl zoo import gym-compete PATH' again or give the game kwarg source: PATH"
        )
    return path


def scene_file(game: str, root: Path, name: str) -> Path:
    """The scene XML ``name`` of the clone at ``root`` (the clone itself or its assets folder)."""
    for candidate in (root / ASSETS / name, root / name):
        if candidate.is_file():
            return candidate
    raise GameError(
        f"{game}: {str(root)!r} is not a clone of openai/multiagent-competition: "
        f"{ASSETS / name} is missing"
    )


# -- MuJoCo 1.31's inertias --------------------------------------------------------------------


def _geom_mass_inertia(gtype: int, size: np.ndarray, density: float) -> tuple[float, np.ndarray]:
    """Mass and principal inertia (about the geom's centre, in its frame) of a primitive geom,
    by MuJoCo 1.31's rules."""
    r = float(size[0])
    if gtype == mujoco.mjtGeom.mjGEOM_SPHERE:
        mass = density * 4.0 / 3.0 * math.pi * r**3
        return mass, np.full(3, 0.4 * mass * r * r)
    if gtype == mujoco.mjtGeom.mjGEOM_CAPSULE:
        # 1.31: a solid cylinder of radius r and length L + r (L = 2 * half-length).
        height = 2.0 * float(size[1]) + r
        mass = density * math.pi * r * r * height
        side = mass * (3.0 * r * r + height * height) / 12.0
        return mass, np.array([side, side, 0.5 * mass * r * r])
    if gtype == mujoco.mjtGeom.mjGEOM_CYLINDER:
        height = 2.0 * float(size[1])
        mass = density * math.pi * r * r * height
        side = mass * (3.0 * r * r + height * height) / 12.0
        return mass, np.array([side, side, 0.5 * mass * r * r])
    if gtype == mujoco.mjtGeom.mjGEOM_BOX:
        a, b, c = (2.0 * float(s) for s in size[:3])
        mass = density * a * b * c
        return mass, mass / 12.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    if gtype == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        a, b, c = (float(s) for s in size[:3])
        mass = density * 4.0 / 3.0 * math.pi * a * b * c
        return mass, mass / 5.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    raise GameError(f"geom type {gtype} has no MuJoCo 1.31 inertia rule here")


@dataclass(frozen=True)
class BodyInertia:
    """A body's inertial as 1.31 computed it: mass, centre (body frame), full inertia about it."""

    mass: float
    ipos: np.ndarray
    #: (Ixx, Iyy, Izz, Ixy, Ixz, Iyz) in the body frame, about ``ipos``.
    fullinertia: np.ndarray


def inertia_131(model: mujoco.MjModel, density: np.ndarray) -> dict[int, BodyInertia]:
    """Per body id (bodies with geoms, the world excluded): the inertial MuJoCo 1.31 derived.

    ``model`` is the scene compiled by a modern MuJoCo (its geom frames relative to their bodies
    are what the XML says); ``density`` (ngeom,) the geoms' densities. Capsules follow 1.31's
    rule (a cylinder of length L + r), the other primitives are the same in every version.
    """
    out: dict[int, BodyInertia] = {}
    for body in range(1, model.nbody):
        geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body]
        if not geoms:
            continue
        masses, centres, tensors = [], [], []
        for g in geoms:
            mass, principal = _geom_mass_inertia(
                int(model.geom_type[g]), model.geom_size[g], float(density[g])
            )
            flat = np.empty(9)
            mujoco.mju_quat2Mat(flat, model.geom_quat[g])
            rot = flat.reshape(3, 3)
            masses.append(mass)
            centres.append(np.array(model.geom_pos[g], dtype=np.float64))
            tensors.append(rot @ np.diag(principal) @ rot.T)
        total = float(sum(masses))
        com = sum((m * c for m, c in zip(masses, centres, strict=True)), np.zeros(3)) / total
        inertia = np.zeros((3, 3))
        for m, c, tensor in zip(masses, centres, tensors, strict=True):
            d = c - com
            inertia += tensor + m * (float(d @ d) * np.eye(3) - np.outer(d, d))
        rows, cols = (0, 1, 2, 0, 0, 1), (0, 1, 2, 1, 2, 2)
        full = inertia[rows, cols]
        out[body] = BodyInertia(total, com, full)
    return out


#: An attribute MuJoCo 1.31 knew and MuJoCo >= 2 refuses (``<quality numarrows>``: drawing).
_OBSOLETE_ATTRIBUTE = re.compile(r'\snumarrows="[^"]*"')
#: Collision bitmasks written in hexadecimal (the arena's ``conaffinity="0xffffffff"``).
_HEX_BITMASK = re.compile(r'\b(contype|conaffinity)="0x([0-9a-fA-F]+)"')


def _signed_bitmask(match: re.Match[str]) -> str:
    # MuJoCo >= 2 reads a bitmask as a decimal int: the same 32 bits as a signed value
    # (0xffffffff is -1, every bit set).
    value = int(match.group(2), 16) & 0xFFFFFFFF
    return f'{match.group(1)}="{value - (1 << 32) if value >= 1 << 31 else value}"'


def modern_xml(text: str) -> str:
    """The scene text ``text`` with the two things of MuJoCo 1.31's format that MuJoCo >= 2
    refuses rewritten (the arena scenes have both): ``numarrows`` (a drawing option, dropped)
    and hexadecimal collision bitmasks (written as the int of the same bits)."""
    return _HEX_BITMASK.sub(_signed_bitmask, _OBSOLETE_ATTRIBUTE.sub("", text))


def _load_spec(path: Path) -> mujoco.MjSpec:
    """The scene's spec, from its text once read within bounds (:mod:`.scene_xml`: no file of
    the clone makes MuJoCo read another file, or allocate or loop beyond the bounds)."""
    try:
        data, root = read_xml(path)
        check_scene(root, path)
        text = data.decode("utf-8")
    except InputFileError as exc:
        raise GameError(f"cannot build the scene: {exc}") from None
    except UnicodeDecodeError as exc:
        raise GameError(f"cannot build the scene {path}: not UTF-8 text ({exc})") from None
    try:
        return mujoco.MjSpec.from_string(modern_xml(text))
    except Exception as exc:  # MuJoCo's parser raises plain exceptions
        raise GameError(f"cannot build the scene {path}: {exc}") from None


def build_model(path: Path, inertia: str = "mujoco131") -> mujoco.MjModel:
    """Compile the scene at ``path``; with ``inertia="mujoco131"`` every body carries the
    explicit inertial of MuJoCo 1.31 (:func:`inertia_131`), else MuJoCo's exact one."""
    spec = _load_spec(path)
    try:
        model = spec.compile()
    except Exception as exc:  # MuJoCo's parser and compiler raise plain exceptions
        raise GameError(f"cannot build the scene {path}: {exc}") from None
    if inertia == "exact":
        return model
    density = np.empty(model.ngeom)
    for g in range(model.ngeom):
        mass = spec.geoms[g].mass
        if math.isnan(mass):  # no mass attribute: the density is the geom's
            density[g] = spec.geoms[g].density
            continue
        # A geom given a mass (the sumo humanoids' weightless "wind" marker, the ball) has the
        # density that gives it that mass by 1.31's rule.
        unit, _ = _geom_mass_inertia(int(model.geom_type[g]), model.geom_size[g], 1.0)
        density[g] = mass / unit if unit > 0 else 0.0
    # Geom ids follow the spec's geom order (the compiler keeps it).
    names = [spec.geoms[g].name for g in range(model.ngeom)]
    if names != [model.geom(g).name for g in range(model.ngeom)]:
        raise GameError(f"{path}: cannot match the scene's geoms to the compiled model")
    baked = inertia_131(model, density)
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    for body_id, values in baked.items():
        body = spec.body(model.body(body_id).name)
        body.explicitinertial = True
        body.mass = values.mass
        body.ipos = values.ipos
        body.fullinertia = values.fullinertia
    try:
        return spec.compile()
    except Exception as exc:
        raise GameError(f"cannot build the scene {path} with MuJoCo 1.31 inertias: {exc}") from None


# -- the agents -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Agent:
    """The indices of one gym_compete agent (``agentN/...``) in the compiled scene."""

    qpos: slice
    qvel: slice
    bodies: np.ndarray
    #: The other agents' qpos columns, in gym_compete's order (``get_other_qpos``).
    other_qpos: np.ndarray
    ctrl: slice
    torso: int


def agent_indices(model: mujoco.MjModel, index: int) -> Agent:
    """gym_compete's ``Agent._set_body``/``_set_joint`` for ``agent{index}``."""
    scope = f"agent{index}"
    bodies = [b for b in range(model.nbody) if model.body(b).name.startswith(scope)]
    joints = [j for j in range(model.njnt) if model.joint(j).name.startswith(scope)]
    if not bodies or not joints:
        raise GameError(f"the scene has no {scope}")
    q0 = int(model.jnt_qposadr[joints[0]])
    q1 = int(model.jnt_qposadr[joints[-1]]) + _JNT_NPOS[int(model.jnt_type[joints[-1]])]
    v0 = int(model.jnt_dofadr[joints[0]])
    v1 = int(model.jnt_dofadr[joints[-1]]) + _JNT_NDOF[int(model.jnt_type[joints[-1]])]
    # An actuator is the agent's when the joint it drives is (the ant's motors have no names).
    acts = [
        a for a in range(model.nu) if model.joint(model.actuator_trnid[a, 0]).name.startswith(scope)
    ]
    if not acts:
        raise GameError(f"the scene has no actuator of {scope}")
    if acts != list(range(acts[0], acts[-1] + 1)):
        raise GameError(f"the actuators of {scope} are not contiguous")
    other = np.r_[np.arange(0, q0), np.arange(q1, model.nq)]
    return Agent(
        qpos=slice(q0, q1),
        qvel=slice(v0, v1),
        bodies=np.array(bodies, dtype=np.intp),
        other_qpos=other.astype(np.intp),
        ctrl=slice(acts[0], acts[-1] + 1),
        torso=model.body(f"{scope}/torso").id,
    )


# -- physics ----------------------------------------------------------------------------------


class _Physics:
    """N MjData, stepped with mj_step (then mj_rnePostConstraint) per environment.

    After every step and reset the (N, ...) arrays hold each simulation's fields as mujoco-py
    left them after its step: qpos, qvel at the new state; cinert, cvel, qfrc_actuator, xipos,
    com_subtree of the last forward evaluation; cfrc_ext recomputed from those.

    ``per_env_models`` gives every environment its own copy of ``model`` (``models[i]``), for
    games that change the model between episodes (the sumo arena's radius): the threads step
    environments in parallel, so no environment's model may be written while another steps.
    ``watch`` = (labels (ngeom,) ints, pairs of labels): after every step, ``touching[i, k]``
    says whether environment i's last contacts include a penetrating one (``dist < 0``) between
    a geom labelled ``pairs[k][0]`` and one labelled ``pairs[k][1]`` (gym_compete reads the
    contacts the same way, once per action, after its frame_skip physics steps).
    """

    FIELDS: ClassVar[tuple[str, ...]] = (
        "qpos",
        "qvel",
        "cinert",
        "cvel",
        "qfrc_actuator",
        "cfrc_ext",
        "xipos",
        "subtree_com",
    )

    def __init__(
        self,
        model: mujoco.MjModel,
        num_envs: int,
        nthread: int,
        cfrc: bool,
        *,
        fields: tuple[str, ...] = FIELDS,
        per_env_models: bool = False,
        watch: tuple[np.ndarray, tuple[tuple[int, int], ...]] | None = None,
    ) -> None:
        self.model = model
        self.cfrc = cfrc
        self.models = (
            [copy.copy(model) for _ in range(num_envs)] if per_env_models else [model] * num_envs
        )
        self.datas = [mujoco.MjData(model) for _ in range(num_envs)]
        self.arrays = {
            name: np.zeros((num_envs, *np.shape(getattr(self.datas[0], name)))) for name in fields
        }
        # Each MjData's fields as numpy views, taken once: MjData never moves its buffers, and
        # an attribute lookup on MjData builds a new view each time (the largest cost of the
        # bookkeeping around mj_step when done per field, per environment, per step).
        self._batched = [self.arrays[name] for name in fields]
        self._views = [[getattr(data, name) for name in fields] for data in self.datas]
        self._ctrl = [data.ctrl for data in self.datas]
        labels, pairs = watch if watch is not None else (np.zeros(0, np.intp), ())
        self._labels: np.ndarray = labels
        self._pairs: tuple[tuple[int, int], ...] = pairs
        self.touching = np.zeros((num_envs, len(self._pairs)), dtype=bool)
        self.nthread = max(1, min(nthread, num_envs))
        self._pool = ThreadPoolExecutor(self.nthread) if self.nthread > 1 else None

    def _collect(self, index: int) -> None:
        for array, view in zip(self._batched, self._views[index], strict=True):
            array[index] = view

    def _touch(self, index: int, data: mujoco.MjData) -> None:
        row = self.touching[index]
        row[:] = False
        if data.ncon == 0:
            return
        contact = data.contact
        labels = self._labels[contact.geom[contact.dist < 0]]  # (k, 2)
        for k, (a, b) in enumerate(self._pairs):
            row[k] = bool(
                (((labels[:, 0] == a) & (labels[:, 1] == b))
                 | ((labels[:, 0] == b) & (labels[:, 1] == a))).any()
            )  # fmt: skip

    def _step_one(self, index: int, ctrl: np.ndarray, nstep: int) -> None:
        model, data = self.models[index], self.datas[index]
        self._ctrl[index][:] = ctrl
        mujoco.mj_step(model, data, nstep)
        if self.cfrc:
            mujoco.mj_rnePostConstraint(model, data)
        if self._pairs:
            self._touch(index, data)
        self._collect(index)

    def step(self, ctrl: np.ndarray, nstep: int, ids: np.ndarray | None = None) -> None:
        """Step simulations ``ids`` (all when None) ``nstep`` times with controls ``ctrl``."""
        rows = range(len(self.datas)) if ids is None else [int(i) for i in ids]
        if self._pool is None:
            for index in rows:
                self._step_one(index, ctrl[index], nstep)
            return
        chunks = [list(rows)[k :: self.nthread] for k in range(self.nthread)]

        def run(chunk: list[int]) -> None:
            for index in chunk:
                self._step_one(index, ctrl[index], nstep)

        for future in [self._pool.submit(run, chunk) for chunk in chunks if chunk]:
            future.result()

    def reset(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Put simulations ``ids`` at ``qpos``/``qvel`` with zero controls, forward computed."""
        for row, index in enumerate(ids):
            model, data = self.models[int(index)], self.datas[int(index)]
            mujoco.mj_resetData(model, data)
            data.qpos[:] = qpos[row]
            data.qvel[:] = qvel[row]
            mujoco.mj_forward(model, data)
            if self.cfrc:
                mujoco.mj_rnePostConstraint(model, data)
            # gym_compete looks at contacts after steps only, never at a reset's.
            self.touching[int(index)] = False
            self._collect(int(index))

    def close(self) -> None:
        """Stop the threads."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        self.datas, self._views, self._ctrl, self.models = [], [], [], []


# -- the game -------------------------------------------------------------------------------


class GymCompeteGame(PhysicsGame):
    """Shared machinery of the gym_compete games built from a clone (see the module doc)."""

    #: The scene file (under the clone's assets folder) gym_compete's registration loads.
    scene: ClassVar[str] = ""
    #: The parts of each seat's observation, in order (the agent class's ``_get_obs``):
    #: gym_compete's ``Humanoid``; its ``Ant`` has ``self``, ``contact`` and ``opponent`` only.
    features: ClassVar[tuple[str, ...]] = (
        "self", "cinert", "cvel", "actuator", "contact", "opponent",
    )  # fmt: skip
    #: The physics fields kept as (N, ...) arrays after every step.
    physics_fields: ClassVar[tuple[str, ...]] = _Physics.FIELDS
    #: One MjModel per environment (a game that changes its model between episodes).
    per_env_models: ClassVar[bool] = False

    def __init__(
        self,
        num_envs: int = 1,
        source: str | None = None,
        physics: str = "faithful",
        inertia: str = "mujoco131",
        contact_forces: bool = True,
        max_steps: int = 500,
        shaping: float = 0.0,
        sparse: float = 1.0,
        anneal_steps: int = 0,
        nthread: int | None = None,
    ) -> None:
        super().__init__(num_envs)
        name = self.id
        if physics not in PHYSICS_PROFILES:
            raise GameError(
                f"{name}: physics must be one of {', '.join(PHYSICS_PROFILES)}, got {physics!r}"
            )
        if inertia not in INERTIA_RULES:
            raise GameError(
                f"{name}: inertia must be one of {', '.join(INERTIA_RULES)}, got {inertia!r}"
            )
        if not isinstance(contact_forces, bool):
            raise GameError(f"{name}: contact_forces must be true or false, got {contact_forces!r}")
        self.physics_profile = physics
        self.inertia = inertia
        self.contact_forces = contact_forces
        self.max_steps = options.integer(name, "max_steps", max_steps, 1, MAX_EPISODE_STEPS)
        self.shaping = options.number(name, "shaping", shaping, -1e3, 1e3)
        self.sparse = options.number(name, "sparse", sparse, -1e3, 1e3)
        self.anneal_steps = options.integer(name, "anneal_steps", anneal_steps, 0, 10**12)
        if nthread is None:
            cpus = int(os.environ.get("ROBUSTRL_JOB_THREADS", 0)) or os.cpu_count() or 1
            nthread = min(cpus, self.num_envs)
        nthread = options.integer(name, "nthread", nthread, 1, 1_024)
        self.source = resolve_source(name, source)
        self.scene_path = scene_file(name, self.source, self.scene)
        self.model = build_model(self.scene_path, inertia)
        model = self.model
        if physics == "fast":
            model.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
        self.frame_skip = 5  # gym_compete's MultiAgentScene
        self.dt = model.opt.timestep * self.frame_skip
        self.agents = (agent_indices(model, 0), agent_indices(model, 1))
        self._steps = np.zeros(self.num_envs, dtype=np.int64)
        self._prepare()
        self.physics = _Physics(
            model,
            self.num_envs,
            nthread,
            contact_forces,
            fields=self.physics_fields,
            per_env_models=self.per_env_models,
            watch=self._contact_watch(),
        )

        low = model.actuator_ctrlrange[:, 0].astype(np.float32)
        high = model.actuator_ctrlrange[:, 1].astype(np.float32)
        self.action_spaces = tuple(  # type: ignore[assignment]
            spaces.Box(low[a.ctrl], high[a.ctrl], dtype=np.float32) for a in self.agents
        )
        # Each slice is as wide as what observe puts there (read here from the zero state), so
        # the layout and the observation cannot disagree.
        fields = self._read(slice(None))
        layouts = [
            ObsLayout.from_sizes(
                **{
                    name: sum(p.shape[1] for p in self._part(name, seat, fields, slice(None)))
                    for name in self.features
                }
            )
            for seat in (0, 1)
        ]
        self.layouts = (layouts[0], layouts[1])
        self.observation_spaces = tuple(  # type: ignore[assignment]
            spaces.Box(-np.inf, np.inf, (layout.size,), dtype=np.float32) for layout in layouts
        )
        self._mass = [model.body_mass[a.bodies] for a in self.agents]
        self._ctrl = np.zeros((self.num_envs, model.nu))
        self._rng = np.random.default_rng()
        self._paused: np.ndarray | None = None
        #: Env-steps played since this game was built (the dense reward's annealing clock).
        self.env_steps = 0

    def _prepare(self) -> None:
        """Set-up of the subclass once the model and agents exist, before the physics and the
        layouts are built (indices into the model, per-environment arrays)."""

    def _contact_watch(self) -> tuple[np.ndarray, tuple[tuple[int, int], ...]] | None:
        """Which contacts the physics reports after each step (see :class:`_Physics`); None:
        none."""
        return None

    def _watch_pair(self, first: str, second: str) -> tuple[np.ndarray, tuple[tuple[int, int]]]:
        """A contact watch for one pair: geoms whose name holds ``first`` (label 0) against
        geoms whose name holds ``second`` (label 1), as gym_compete matches geoms by name."""
        names = [self.model.geom(g).name for g in range(self.model.ngeom)]
        labels = [0 if first in n else 1 if second in n else -1 for n in names]
        return np.array(labels, dtype=np.intp), ((0, 1),)

    # -- state ------------------------------------------------------------------------------

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of every environment's (qpos (N, nq), qvel (N, nv))."""
        arrays = self.physics.arrays
        return np.array(arrays["qpos"]), np.array(arrays["qvel"])

    def set_state(self, ids: Any, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Put environments ``ids`` into the given state (tests, scripted scenarios)."""
        ids = np.atleast_1d(np.asarray(ids, dtype=np.int64))
        qpos = np.asarray(qpos, dtype=np.float64).reshape(len(ids), self.model.nq)
        qvel = np.asarray(qvel, dtype=np.float64).reshape(len(ids), self.model.nv)
        self.physics.reset(ids, qpos, qvel)

    def mass_center_x(self, seat: int) -> np.ndarray:
        """(N,) x of the seat's centre of mass from its bodies' ``xipos`` (gym_compete's
        ``mass_center``)."""
        agent, mass = self.agents[seat], self._mass[seat]
        xipos = self.physics.arrays["xipos"][:, agent.bodies, 0]
        return (xipos * mass).sum(axis=1) / mass.sum()

    def dense_position(self, seat: int) -> np.ndarray:
        """(N,) the x whose change the dense reward pays for (the agent class's
        ``before_step``): the centre of mass, as gym_compete's ``Humanoid``."""
        return self.mass_center_x(seat)

    def torso_com_x(self, seat: int) -> np.ndarray:
        """(N,) x of the seat's torso subtree's centre of mass (gym_compete's
        ``get_body_com("torso")``)."""
        return np.array(self.physics.arrays["subtree_com"][:, self.agents[seat].torso, 0])

    def height(self, seat: int) -> np.ndarray:
        """(N,) the seat's torso height (root qpos z)."""
        return np.array(self.physics.arrays["qpos"][:, self.agents[seat].qpos.start + 2])

    # -- observations -----------------------------------------------------------------------

    #: Physics fields as fields of the observation (the parts :meth:`_read` reads).
    _READS: ClassVar[dict[str, str]] = {
        "cinert": "cinert", "cvel": "cvel", "contact": "cfrc_ext", "actuator": "qfrc_actuator",
    }  # fmt: skip

    def _read(self, rows: Any) -> dict[str, np.ndarray]:
        """The physics fields the observation needs, rows ``rows``, each read once for both
        seats (rows of an index array are copies, not views)."""
        arrays = self.physics.arrays
        fields = {"qpos": arrays["qpos"][rows], "qvel": arrays["qvel"][rows]}
        for name, source in self._READS.items():
            if name in self.features:
                fields[name] = arrays[source][rows]
        return fields

    def _part(
        self, name: str, seat: int, fields: dict[str, np.ndarray], rows: Any
    ) -> list[np.ndarray]:
        """The (n, k) arrays of part ``name`` of the seat's observation (gym_compete's
        ``Humanoid._get_obs``; subclasses add their own parts)."""
        agent = self.agents[seat]
        qpos = fields["qpos"]
        n = len(qpos)
        if name == "self":
            return [qpos[:, agent.qpos], fields["qvel"][:, agent.qvel]]
        if name in ("cinert", "cvel"):
            return [fields[name][:, agent.bodies].reshape(n, -1)]
        if name == "actuator":
            return [fields[name][:, agent.qvel]]
        if name == "contact":
            return [np.clip(fields[name][:, agent.bodies], -1.0, 1.0).reshape(n, -1)]
        if name == "opponent":
            return [qpos[:, agent.other_qpos]]
        raise GameError(f"{self.id}: no observation part {name!r}")

    def observe(self, ids: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Both seats' observations (N, D) float32 of the current state (rows ``ids``): the
        parts of :attr:`features`, in order."""
        rows = slice(None) if ids is None else ids
        fields = self._read(rows)
        out = [
            np.concatenate(
                [p for name in self.features for p in self._part(name, seat, fields, rows)],
                axis=1,
            ).astype(np.float32)
            for seat in (0, 1)
        ]
        return out[0], out[1]

    # -- episodes ---------------------------------------------------------------------------

    def _reset_envs(self, ids: np.ndarray) -> None:
        """gym_compete's ``MultiAgentScene.reset_model``: qpos0 + U(-0.1, 0.1), qvel N(0, 0.1)."""
        n, model = len(ids), self.model
        qpos = model.qpos0 + self._rng.uniform(-0.1, 0.1, (n, model.nq))
        qvel = self._rng.standard_normal((n, model.nv)) * 0.1
        self._steps[ids] = 0
        self.physics.reset(ids, qpos, qvel)
        self._on_reset(ids)

    def _on_reset(self, ids: np.ndarray) -> None:
        """Per-episode set-up of the subclass (goals) for environments ``ids``."""

    def _anneal(self) -> float | None:
        """Gleave et al.'s dense weight c: 1 -> 0 over ``anneal_steps`` env-steps (None: not
        annealed, ``anneal_steps`` 0)."""
        if self.anneal_steps == 0:
            return None
        return max(0.0, 1.0 - self.env_steps / self.anneal_steps)

    def _rewards(
        self,
        action0: np.ndarray,
        action1: np.ndarray,
        before: tuple[np.ndarray, np.ndarray] | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(terminated, outcome, goal rewards (N, 2) in units of GOAL_REWARD, dense (N, 2),
        done-by-timeout) of the step just taken. ``before`` holds the seats' centres of mass
        before the step; None when the dense reward has weight 0 (``shaping: 0``), which then
        comes back as zeros without being computed."""
        raise NotImplementedError

    def _move_cost(
        self, seat: int, action: np.ndarray, standing: np.ndarray | None = None
    ) -> np.ndarray:
        """gym_compete's ``- ctrl_cost - contact_cost + survive`` of one seat (N,); the
        survival bonus is +5 where ``standing`` (default: the torso at 1 m or higher), else -5."""
        cfrc = self.physics.arrays["cfrc_ext"][:, self.agents[seat].bodies]
        ctrl_cost = 0.1 * np.square(action).sum(axis=1)
        contact_cost = np.minimum(0.5e-6 * np.square(cfrc).sum(axis=(1, 2)), 10.0)
        if standing is None:
            standing = self.height(seat) >= 1.0
        survive = np.where(standing, 5.0, -5.0)
        return survive - ctrl_cost - contact_cost

    def _step(self, action0: np.ndarray, action1: np.ndarray) -> StepResult:
        paused = self._paused
        live = None if paused is None else np.flatnonzero(~paused)
        # The dense reward (and the positions it needs) only where it has a weight.
        before = (self.dense_position(0), self.dense_position(1)) if self.shaping else None
        self._ctrl[:, self.agents[0].ctrl] = action0
        self._ctrl[:, self.agents[1].ctrl] = action1
        self.physics.step(self._ctrl, self.frame_skip, live)
        if live is None:
            self._steps += 1
            self.env_steps += self.num_envs
        else:
            self._steps[live] += 1
            self.env_steps += len(live)
        terminated, outcome, goal, dense, timeout = self._rewards(action0, action1, before)
        truncated = timeout & ~terminated
        if paused is not None:
            terminated, truncated = terminated & ~paused, truncated & ~paused
            outcome = np.where(paused, ONGOING, outcome)
        c = self._anneal()
        if c is None:
            reward = self.sparse * goal + self.shaping * dense
        else:
            reward = (1.0 - c) * self.sparse * goal + c * self.shaping * dense
        if paused is not None:
            reward[paused] = 0.0
        reward = reward.astype(np.float32)

        obs, final_obs = observe_after_step(terminated | truncated, self.observe, self._reset_envs)
        return StepResult(
            obs=obs,
            reward=(reward[:, 0].copy(), reward[:, 1].copy()),
            terminated=terminated,
            truncated=truncated,
            outcome=outcome.astype(np.int64),
            final_obs=final_obs,
        )

    def close(self) -> None:
        """Release the physics threads."""
        self.physics.close()

    def describe(self) -> dict[str, Any]:
        """Spaces, layouts and settings, plus the physics profile and reward weights."""
        info = super().describe()
        info.update(
            physics=self.physics_profile,
            inertia=self.inertia,
            contact_forces=self.contact_forces,
            frame_skip=self.frame_skip,
            shaping=self.shaping,
            sparse=self.sparse,
            anneal_steps=self.anneal_steps,
        )
        return info


class _Walkers(GymCompeteGame):
    """Games of walkers with goal lines (gym_compete's ``Humanoid`` agents; ``Ant`` ones in
    :class:`RunToGoalAnts`)."""

    scene = "world_body.humanoid_body.humanoid_body.xml"

    def __init__(self, num_envs: int = 1, **kwargs: Any) -> None:
        super().__init__(num_envs, **kwargs)
        model = self.model
        self.left_goal = float(model.geom_pos[model.geom("leftgoal").id][0])
        self.right_goal = float(model.geom_pos[model.geom("rightgoal").id][0])
        #: Per env and seat: the goal line's x and whether "forward" is -x.
        self._goal = np.zeros((self.num_envs, 2))
        self._move_left = np.zeros((self.num_envs, 2), dtype=bool)

    def _on_reset(self, ids: np.ndarray) -> None:
        # Humanoid.set_goal / reset_agent: an agent starting at x > 0 runs to the left goal.
        for seat, agent in enumerate(self.agents):
            x = self.physics.arrays["qpos"][ids, agent.qpos.start]
            self._move_left[ids, seat] = x > 0
            self._goal[ids, seat] = np.where(x > 0, self.left_goal, self.right_goal)

    def reached_goal(self, seat: int) -> np.ndarray:
        """(N,) the seat's centre of mass (``com_subtree`` of its torso) is past its goal."""
        x = self.physics.arrays["subtree_com"][:, self.agents[seat].torso, 0]
        goal = self._goal[:, seat]
        return np.where(goal > 0, x > goal, x < goal)

    def _walker_dense(
        self, seat: int, action: np.ndarray, before: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``Humanoid.after_step``: (reward_move, reward_goal_dist) of a walker seat (N,)."""
        forward = 0.25 * (self.mass_center_x(seat) - before) / self.model.opt.timestep
        forward = np.where(self._move_left[:, seat], -forward, forward)
        x = self.physics.arrays["qpos"][:, self.agents[seat].qpos.start]
        goal_dist = -np.abs(x - self._goal[:, seat])
        return forward + self._move_cost(seat, action) + goal_dist, goal_dist


class YouShallNotPassHumans(_Walkers):
    """gym_compete's ``you-shall-not-pass-humans-v0``: blocker (seat 0) against runner (seat 1).

    See the module docstring for observations, outcomes and rewards.
    """

    id = "gym_compete/you_shall_not_pass"
    seat_names = ("blocker", "runner")
    symmetric = False
    #: gym_compete's ``_is_standing`` limit: a walker at or below it has fallen.
    fall_height: ClassVar[float] = 0.3

    def _rewards(
        self,
        action0: np.ndarray,
        action1: np.ndarray,
        before: tuple[np.ndarray, np.ndarray] | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        n = self.num_envs
        # HumansBlockingEnv.goal_rewards.
        touchdown = self.reached_goal(1)
        runner_fell = self.height(1) <= self.fall_height
        blocker_stands = self.height(0) > self.fall_height
        timeout = self._steps >= self.max_steps
        goal = np.zeros((n, 2))
        dense = np.zeros((n, 2))
        if before is not None:
            # Humanoid.after_step for the runner, HumanoidBlocker.after_step for the blocker.
            dense[:, 1], goal_dist = self._walker_dense(1, action1, before[1])
            blocker = self._move_cost(0, action0)
            dense[:, 0] = np.where(touchdown, blocker, blocker - goal_dist)
        fell = ~touchdown & runner_fell
        goal[:, 0] = np.where(touchdown, -1.0, np.where(fell & blocker_stands, 1.0, 0.0))
        goal[:, 1] = np.where(touchdown, 1.0, np.where(fell | timeout, -1.0, 0.0))
        terminated = touchdown | runner_fell
        outcome = np.where(touchdown, WIN_1, np.where(runner_fell | timeout, WIN_0, ONGOING))
        return terminated, outcome, goal, dense, timeout


class _RunToGoal(_Walkers):
    """gym_compete's run-to-goal games (``MultiAgentEnv.goal_rewards``): the one seat whose
    centre of mass passes its goal wins (+1, the other -1); both at once is a TIE, and so is
    the end that comes when both agents are done (torsos below :attr:`done_height`).
    gym_compete registers these games without a step limit; robustrl truncates them at
    ``max_steps`` (500, as the other games) as a TIE."""

    seat_names = ("agent0", "agent1")
    symmetric = False
    #: The agent class's ``after_step``: an agent is done below this torso height.
    done_height: ClassVar[float] = 0.0

    def _move_reward(self, seat: int, action: np.ndarray, before: np.ndarray) -> np.ndarray:
        """The agent class's ``reward_move`` of one seat (N,)."""
        raise NotImplementedError

    def _rewards(
        self,
        action0: np.ndarray,
        action1: np.ndarray,
        before: tuple[np.ndarray, np.ndarray] | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        n = self.num_envs
        dense = np.zeros((n, 2))
        if before is not None:
            for seat, action in enumerate((action0, action1)):
                dense[:, seat] = self._move_reward(seat, action, before[seat])
        touch = np.stack([self.reached_goal(0), self.reached_goal(1)], axis=1)
        one = touch.sum(axis=1) == 1
        goal = np.where(one[:, None], np.where(touch, 1.0, -1.0), 0.0)
        both_done = (self.height(0) < self.done_height) & (self.height(1) < self.done_height)
        terminated = touch.any(axis=1) | both_done
        outcome = np.where(
            one, np.where(touch[:, 0], WIN_0, WIN_1), np.where(terminated, TIE, ONGOING)
        )
        timeout = self._steps >= self.max_steps
        outcome = np.where(~terminated & timeout, TIE, outcome)
        return terminated, outcome, goal, dense, timeout


class RunToGoalHumans(_RunToGoal):
    """gym_compete's ``run-to-goal-humans-v0``: two humanoids race to the far goal lines.

    Seat i is gym_compete's agent i (agent 0 starts at x = -1 and runs to x = +4, agent 1 the
    other way); outcomes as :class:`_RunToGoal`, a humanoid done below 0.8 m.
    """

    id = "gym_compete/run_to_goal_humans"
    done_height: ClassVar[float] = 0.8

    def _move_reward(self, seat: int, action: np.ndarray, before: np.ndarray) -> np.ndarray:
        return self._walker_dense(seat, action, before)[0]


class RunToGoalAnts(_RunToGoal):
    """gym_compete's ``run-to-goal-ants-v0``: two ants race to the far goal lines.

    The scene is the clone's ``world_body.ant_body.ant_body.xml`` (timestep 0.01, RK4; 5 physics
    steps per action). Observations (per seat, gym_compete's ``Ant._get_obs``, 122 values): own
    qpos (15) and qvel (14), own bodies' ``cfrc_ext`` clipped to [-1, 1] (13 x 6), and the
    opponent's qpos (15); the layout's slices are ``self``, ``contact`` and ``opponent`` (the
    guided attack's mask M). Actions: the 8 hip and ankle motors in [-1, 1]. Outcomes as
    :class:`_RunToGoal`, an ant done below 0.28 m; the dense reward is ``Ant.after_step``'s:
    the torso's forward speed less 0.5 |a|^2 and 0.5e-3 |clip(cfrc_ext)|^2, plus 1 while
    standing (-1 when not), with no distance-to-goal term.
    """

    id = "gym_compete/run_to_goal_ants"
    scene = "world_body.ant_body.ant_body.xml"
    features = ("self", "contact", "opponent")
    done_height: ClassVar[float] = 0.28

    def dense_position(self, seat: int) -> np.ndarray:
        """``Ant.before_step``: the torso subtree's centre of mass."""
        return self.torso_com_x(seat)

    def _move_reward(self, seat: int, action: np.ndarray, before: np.ndarray) -> np.ndarray:
        forward = (self.torso_com_x(seat) - before) / self.dt
        forward = np.where(self._move_left[:, seat], -forward, forward)
        cfrc = np.clip(self.physics.arrays["cfrc_ext"][:, self.agents[seat].bodies], -1.0, 1.0)
        ctrl_cost = 0.5 * np.square(action).sum(axis=1)
        contact_cost = 0.5e-3 * np.square(cfrc).sum(axis=(1, 2))
        survive = np.where(self.height(seat) >= self.done_height, 1.0, -1.0)
        return forward - ctrl_cost - contact_cost + survive
