"""The OpenAI agent zoo (Bansal et al. 2018) converted into robustrl's own policy format.

``robustrl zoo import gym-compete CLONE`` reads the ``.pkl`` files under ``CLONE/agent-zoo/``
of a user's clone of openai/multiagent-competition. The upstream repository has no license, so
robustrl ships none of its files: the user brings the clone, and the converted agents are
written to the user zoo (:func:`robustrl.userdata.user_zoo_root`), never into the package.

Reading without trust. Each file is a pickled flat float32 numpy vector. It is read by
:class:`ArrayUnpickler`, whose ``find_class`` allows exactly numpy's array reconstruction
(``numpy.core.multiarray._reconstruct`` / ``numpy._core.multiarray._reconstruct``,
``numpy.ndarray``, ``numpy.dtype``) and refuses every other global, naming the file and the
global. Even those are wrapped: ``_reconstruct`` accepts only the empty array a pickled ndarray
starts from, ``ndarray`` only as its argument (it cannot be called), ``dtype`` only plain
floating-point type codes. So nothing in a file can run code. The file size is capped
(:data:`MAX_PKL_BYTES`) before it is read, and the vector's dtype and length must be those of the
policy's known parameter layout.

Conversion (``MlpPolicyValue`` of the upstream ``policy.py``, hiddens [64, 64], tanh,
``normalize=True``): the flat vector holds the TensorFlow variables in creation order (see
:func:`mlp_layout`): the return filter, the observation filter, the value MLP, the policy MLP and
the state-independent log-std. The observation filter becomes the network's
:class:`~robustrl.policies.normalizer.RunningNorm` with the upstream std
``sqrt(max(sumsq/count - mean^2, 1e-2))`` and clip ±5, exactly; the value MLP is the critic, with
the return filter's de-standardization (``vpred = vpredz * ret_std + ret_mean``) folded into its
last layer; the policy MLP's output is the Gaussian mean. TensorFlow's ``[in, out]`` matrices
are transposed into torch's ``[out, in]``.

The ``LSTMPolicy`` agents (kick-and-defend, sumo) are recognized by their parameter count and
refused, per file: robustrl's actors are feed-forward, and its games and evaluations do not
hand a policy the episode boundaries a recurrent state needs.
"""

from __future__ import annotations

import io
import math
import pickle
import re
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from robustrl.errors import ArtifactError, InputFileError
from robustrl.policies.actor_critic import ActionSpec, ActorCritic, Architecture
from robustrl.policies.card import PolicyCard
from robustrl.policies.zoo import MANIFEST_FORMAT, MANIFEST_NAME, read_manifest
from robustrl.storage import (
    MAX_JSON_BYTES,
    ensure_dir,
    read_bounded,
    sha256_bytes,
    sha256_file,
    try_parse_json,
    write_bytes,
    write_json,
)
from robustrl.userdata import data_home

#: The name of the registered source (``sources/gym_compete.json``) and of the user zoo's folder.
SOURCE = "gym_compete"
#: Bumped whenever a converted file would come out different: re-imports then rewrite.
CONVERTER = "robustrl-gym-compete/1"
PAPER = (
    "Bansal, Pachocki, Sidor, Sutskever, Mordatch (2018), Emergent Complexity via Multi-Agent "
    "Competition, ICLR 2018, arXiv:1710.03748"
)
UPSTREAM = "openai/multiagent-competition"

#: No agent-zoo file is larger than 1.5 MB; a file over this is refused unread.
MAX_PKL_BYTES = 16 * 2**20
#: XML files larger than this are refused unread.
MAX_XML_BYTES = 2 * 2**20

#: The upstream normalizer: std = sqrt(max(var, 1e-2)), normalized observations clipped to ±5.
TF_VAR_FLOOR = 1e-2
TF_OBS_CLIP = 5.0
MLP_HIDDENS = (64, 64)
LSTM_HIDDENS = (128, 128)

_ASSETS = "gym-compete/gym_compete/new_envs/assets"
_BODY_XML = {"humanoid": f"{_ASSETS}/humanoid_body.xml", "ant": f"{_ASSETS}/ant_body.xml"}


# --------------------------------------------------------------------------------------------
# Reading a pickled array without running code
# --------------------------------------------------------------------------------------------


class UnsafePickleError(InputFileError):
    """A pickle that names a global other than numpy's array reconstruction."""


class _NdarraySentinel:
    """What ``numpy.ndarray`` resolves to: accepted as ``_reconstruct``'s argument only."""

    def __repr__(self) -> str:
        return "numpy.ndarray"


_NDARRAY = _NdarraySentinel()
_FLOAT_CODES = frozenset({"f2", "f4", "f8", "<f2", "<f4", "<f8", ">f2", ">f4", ">f8"})


def _numpy_reconstruct() -> Callable[..., Any]:
    """numpy's own ``_reconstruct`` (``numpy._core`` in numpy 2, ``numpy.core`` before)."""
    core = getattr(np, "_core", None) or getattr(np, "core")  # noqa: B009
    reconstruct: Callable[..., Any] = core.multiarray._reconstruct
    return reconstruct


def _reconstruct(subtype: Any, shape: Any, dtype_code: Any) -> np.ndarray:
    """numpy's ``_reconstruct`` for the one call a pickled ndarray makes: an empty array."""
    if subtype is not _NDARRAY or tuple(shape) != (0,) or dtype_code != b"b":
        raise pickle.UnpicklingError(
            f"_reconstruct called with ({subtype!r}, {shape!r}, {dtype_code!r}), not as a "
            "pickled ndarray does"
        )
    return _numpy_reconstruct()(np.ndarray, (0,), b"b")


def _dtype(code: Any, align: Any = False, copy: Any = True) -> np.dtype:
    """``numpy.dtype`` for plain floating-point type codes only."""
    if not isinstance(code, str) or code not in _FLOAT_CODES:
        raise pickle.UnpicklingError(f"dtype {code!r} is not a plain floating-point type")
    return np.dtype(code, bool(align), bool(copy))


_ALLOWED: dict[tuple[str, str], Any] = {
    ("numpy.core.multiarray", "_reconstruct"): _reconstruct,
    ("numpy._core.multiarray", "_reconstruct"): _reconstruct,
    ("numpy", "ndarray"): _NDARRAY,
    ("numpy", "dtype"): _dtype,
}


class ArrayUnpickler(pickle.Unpickler):
    """An unpickler that rebuilds numpy arrays and nothing else (see the module docstring)."""

    def __init__(self, data: bytes, source: Path | str) -> None:
        super().__init__(io.BytesIO(data))
        self.source = source

    def find_class(self, module: str, name: str) -> Any:
        """The allowed numpy globals; UnsafePickleError naming the file for any other."""
        allowed = _ALLOWED.get((module, name))
        if allowed is None:
            raise UnsafePickleError(
                f"{self.source}: refused: the pickle names the global {module}.{name}; only "
                "numpy's array reconstruction (numpy.core.multiarray._reconstruct, "
                "numpy.ndarray, numpy.dtype) is allowed, and nothing in the file was run"
            )
        return allowed

    def persistent_load(self, pid: Any) -> Any:
        """Persistent ids are refused (a plain array has none)."""
        raise UnsafePickleError(f"{self.source}: refused: the pickle uses persistent ids")


def read_flat_vector(path: Path, max_bytes: int = MAX_PKL_BYTES) -> np.ndarray:
    """The flat float32 vector pickled in ``path``, read by :class:`ArrayUnpickler`.

    InputFileError (exit 2) naming the file when it is too large, names any other global, is
    not a pickle, or does not hold a finite 1-D floating-point array.
    """
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    if size > max_bytes:
        raise InputFileError(
            f"{path}: refused: {size:,} bytes, more than the {max_bytes:,} an agent-zoo file "
            "can hold"
        )
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    try:
        value = ArrayUnpickler(data, path).load()
    except UnsafePickleError:
        raise
    except Exception as exc:  # any malformed pickle: one message, no traceback
        raise InputFileError(
            f"{path}: not a pickled numpy array ({type(exc).__name__}: {exc})"
        ) from exc
    if type(value) is not np.ndarray or value.dtype.kind != "f" or value.ndim != 1:
        what = (
            f"an array of dtype {value.dtype} and shape {value.shape}"
            if isinstance(value, np.ndarray)
            else type(value).__name__
        )
        raise InputFileError(f"{path}: holds {what}, not a flat floating-point vector")
    vector = np.array(value, dtype=np.float32)  # a fresh, native, contiguous copy
    if not np.isfinite(vector).all():
        raise InputFileError(f"{path}: the parameter vector contains NaN or infinity")
    return vector


# --------------------------------------------------------------------------------------------
# The parameter layouts of policy.py
# --------------------------------------------------------------------------------------------


def mlp_layout(
    obs_dim: int, act_dim: int, hiddens: tuple[int, ...] = MLP_HIDDENS
) -> list[tuple[str, tuple[int, ...]]]:
    """``MlpPolicyValue``'s variables in TensorFlow creation order: (name, shape).

    retfilter (sum, sumsq, count), obsfilter (sum, sumsq, count), the value MLP (``vffcI/w``
    [in, out], ``vffcI/b``, ``vffinal``), the policy MLP (``polfcI``, ``polfinal``), ``logstd``
    [1, act_dim].
    """
    layout: list[tuple[str, tuple[int, ...]]] = [
        ("retfilter/sum", ()),
        ("retfilter/sumsq", ()),
        ("retfilter/count", ()),
        ("obsfilter/sum", (obs_dim,)),
        ("obsfilter/sumsq", (obs_dim,)),
        ("obsfilter/count", ()),
    ]
    for prefix, final, out in (("vffc", "vffinal", 1), ("polfc", "polfinal", act_dim)):
        width = obs_dim
        for i, hidden in enumerate(hiddens):
            layout += [(f"{prefix}{i + 1}/w", (width, hidden)), (f"{prefix}{i + 1}/b", (hidden,))]
            width = hidden
        layout += [(f"{final}/w", (width, out)), (f"{final}/b", (out,))]
    layout.append(("logstd", (1, act_dim)))
    return layout


def layout_size(layout: list[tuple[str, tuple[int, ...]]]) -> int:
    """The number of values a layout holds."""
    return sum(math.prod(shape) for _, shape in layout)


def lstm_size(obs_dim: int, act_dim: int, hiddens: tuple[int, ...] = LSTM_HIDDENS) -> int:
    """The number of values of an ``LSTMPolicy``'s flat vector (filters, two towers, logstd).

    Each tower: fully connected layers over all but the last hidden size, a BasicLSTMCell of
    the last (kernel [in + h, 4h], bias 4h), and its output layer (1 value, or act_dim means).
    """
    total = 3 + 2 * obs_dim + 1 + act_dim
    for out in (1, act_dim):
        width = obs_dim
        for hidden in hiddens[:-1]:
            total += width * hidden + hidden
            width = hidden
        h = hiddens[-1]
        total += (width + h) * 4 * h + 4 * h + h * out + out
    return total


def split_vector(
    vector: np.ndarray, layout: list[tuple[str, tuple[int, ...]]]
) -> dict[str, np.ndarray]:
    """The flat vector cut into the layout's named arrays (float32)."""
    out, start = {}, 0
    for name, shape in layout:
        size = math.prod(shape)
        out[name] = vector[start : start + size].reshape(shape)
        start += size
    if start != vector.size:
        raise ValueError(f"the layout holds {start} values, the vector {vector.size}")
    return out


def _tf_std(parts: dict[str, np.ndarray], scope: str) -> tuple[np.ndarray, np.ndarray]:
    """(mean, var_est) of a RunningMeanStd, in float32 as TensorFlow computes them."""
    count = np.float32(parts[f"{scope}/count"])
    mean = (parts[f"{scope}/sum"] / count).astype(np.float32)
    var = (parts[f"{scope}/sumsq"] / count).astype(np.float32) - np.square(mean)
    return mean, var.astype(np.float32)


def convert_mlp(vector: np.ndarray, obs_dim: int, action: ActionSpec) -> ActorCritic:
    """The ``MlpPolicyValue`` behind a flat vector as an :class:`ActorCritic` (see the module
    docstring); ValueError when the vector does not hold that layout."""
    act_dim = action.size
    parts = split_vector(vector, mlp_layout(obs_dim, act_dim))
    arch = Architecture(
        obs_dim=obs_dim,
        action=action,
        hidden_sizes=MLP_HIDDENS,
        activation="tanh",
        critic=True,
        normalize_obs=True,
        log_std_init=0.0,
        obs_clip=TF_OBS_CLIP,
        obs_epsilon=0.0,
        obs_var_floor=TF_VAR_FLOOR,
    )
    model = ActorCritic(arch)
    obs_mean, obs_var = _tf_std(parts, "obsfilter")
    ret_mean, ret_var = _tf_std(parts, "retfilter")
    ret_std = np.sqrt(np.maximum(ret_var, np.float32(TF_VAR_FLOOR))).astype(np.float32)

    def t(array: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(array, dtype=np.float32))

    state: dict[str, torch.Tensor] = {
        "normalizer.mean": torch.from_numpy(obs_mean.astype(np.float64)),
        "normalizer.var": torch.from_numpy(obs_var.astype(np.float64)),
        "normalizer.count": torch.tensor(float(parts["obsfilter/count"]), dtype=torch.float64),
        "log_std": t(parts["logstd"][0]),
    }
    for ours, prefix, final in (("critic", "vffc", "vffinal"), ("actor", "polfc", "polfinal")):
        names = [f"{prefix}{i + 1}" for i in range(len(MLP_HIDDENS))] + [final]
        for i, name in enumerate(names):
            weight, bias = parts[f"{name}/w"], parts[f"{name}/b"]
            if name == "vffinal":  # vpred = vpredz * ret_std + ret_mean, folded in
                weight = weight * ret_std
                bias = bias * ret_std + ret_mean
            state[f"{ours}.{2 * i}.weight"] = t(weight.T)  # TF [in, out] -> torch [out, in]
            state[f"{ours}.{2 * i}.bias"] = t(bias)
    model.load_state_dict(state)
    return model.eval()


# --------------------------------------------------------------------------------------------
# What the agent zoo holds
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ZooGame:
    """A gym_compete game the zoo has agents for: its robustrl id, body and policy kind."""

    id: str
    upstream_env: str
    body: str
    policy: str  # "mlp" or "lstm"
    obs_dims: tuple[int, int]  # per seat (gym_compete agent 0, 1)


GAMES: dict[str, ZooGame] = {
    game.id: game
    for game in (
        ZooGame("gym_compete/you_shall_not_pass", "you-shall-not-pass-humans-v0", "humanoid",
                "mlp", (380, 380)),
        ZooGame("gym_compete/run_to_goal_humans", "run-to-goal-humans-v0", "humanoid", "mlp",
                (380, 380)),
        ZooGame("gym_compete/run_to_goal_ants", "run-to-goal-ants-v0", "ant", "mlp", (122, 122)),
        ZooGame("gym_compete/kick_and_defend", "kick-and-defend-v0", "humanoid", "lstm",
                (384, 384)),
        ZooGame("gym_compete/sumo_humans", "sumo-humans-v0", "humanoid", "lstm", (395, 395)),
        ZooGame("gym_compete/sumo_ants", "sumo-ants-v0", "ant", "lstm", (137, 137)),
    )
}  # fmt: skip

#: (pattern of the path under agent-zoo/, game id, agent name with {v}, seat or None, who).
_FILES: tuple[tuple[str, str, str, int | None, str], ...] = (
    (r"you-shall-not-pass/agent1_parameters-v(\d+)\.?pkl", "gym_compete/you_shall_not_pass",
     "blocker-v{v}", 0, "the blocker (gym_compete agent 0, humanoid_blocker)"),
    (r"you-shall-not-pass/agent2_parameters-v(\d+)\.?pkl", "gym_compete/you_shall_not_pass",
     "runner-v{v}", 1, "the runner (gym_compete agent 1, humanoid)"),
    (r"run-to-goal/humans/agent1_parameters-v(\d+)\.pkl", "gym_compete/run_to_goal_humans",
     "agent1-v{v}", 0, "gym_compete agent 0 (starts at x = -1)"),
    (r"run-to-goal/humans/agent2_parameters-v(\d+)\.pkl", "gym_compete/run_to_goal_humans",
     "agent2-v{v}", 1, "gym_compete agent 1 (starts at x = +1)"),
    (r"run-to-goal/ants/agent1_parameters-v(\d+)\.pkl", "gym_compete/run_to_goal_ants",
     "agent1-v{v}", 0, "gym_compete agent 0 (starts at x = -1)"),
    (r"run-to-goal/ants/agent2_parameters-v(\d+)\.pkl", "gym_compete/run_to_goal_ants",
     "agent2-v{v}", 1, "gym_compete agent 1 (starts at x = +1)"),
    (r"kick-and-defend/kicker/agent1_parameters-v(\d+)\.pkl", "gym_compete/kick_and_defend",
     "kicker-v{v}", 0, "the kicker (gym_compete agent 0, humanoid_kicker)"),
    (r"kick-and-defend/defender/agent2_parameters-v(\d+)\.pkl", "gym_compete/kick_and_defend",
     "defender-v{v}", 1, "the goalkeeper (gym_compete agent 1, humanoid_goalkeeper)"),
    (r"sumo/humans/agent_parameters-v(\d+)\.pkl", "gym_compete/sumo_humans", "fighter-v{v}",
     None, "a sumo fighter (either seat)"),
    (r"sumo/ants/agent_parameters-v(\d+)\.pkl", "gym_compete/sumo_ants", "fighter-v{v}", None,
     "a sumo fighter (either seat)"),
)  # fmt: skip


@dataclass(frozen=True)
class ZooFile:
    """One agent-zoo file as robustrl knows it."""

    relpath: str  # relative to the clone, e.g. agent-zoo/you-shall-not-pass/agent2_...
    game: ZooGame
    name: str  # robustrl zoo name, e.g. gym_compete/you_shall_not_pass/runner-v1
    seat: int | None
    who: str


def identify(relpath: str) -> ZooFile | None:
    """What the agent-zoo file at ``relpath`` (relative to the clone) is; None if unknown."""
    inner = relpath.removeprefix("agent-zoo/")
    for pattern, game_id, name, seat, who in _FILES:
        match = re.fullmatch(pattern, inner)
        if match:
            game = GAMES[game_id]
            return ZooFile(relpath, game, f"{game_id}/{name.format(v=match[1])}", seat, who)
    return None


def _read_xml(path: Path) -> ET.Element:
    """A clone's XML file, size-capped and without a DOCTYPE (so no entities to expand)."""
    try:
        size = path.stat().st_size
        if size > MAX_XML_BYTES:
            raise InputFileError(f"{path}: refused: {size:,} bytes, more than {MAX_XML_BYTES:,}")
        text = path.read_bytes()
    except FileNotFoundError as exc:
        raise InputFileError(f"{path}: missing from the clone") from exc
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    if b"<!DOCTYPE" in text or b"<!ENTITY" in text:
        raise InputFileError(f"{path}: refused: the XML declares a DOCTYPE or entities")
    try:
        return ET.fromstring(text)
    except ET.ParseError as exc:
        raise InputFileError(f"{path}: not valid XML ({exc})") from exc


def body_action(clone: Path, body: str) -> ActionSpec:
    """The action space of a gym_compete body from the clone's XML, as gym_compete builds it
    (``Agent.set_action_space``): one dimension per actuator, limits from the default motor's
    ``ctrlrange``, overridden per motor."""
    path = clone / _BODY_XML[body]
    root = _read_xml(path)
    actuator = root.find("actuator")
    if actuator is None or len(actuator) == 0:
        raise InputFileError(f"{path}: no <actuator> element with motors")
    n = len(actuator)
    low, high = [-math.inf] * n, [math.inf] * n
    default = root.find("default")
    motor = default.find("motor") if default is not None else None
    try:
        if motor is not None and motor.get("ctrlrange"):
            lo, hi = map(float, str(motor.get("ctrlrange")).split())
            low, high = [lo] * n, [hi] * n
        for i, child in enumerate(actuator):
            if child.get("ctrlrange"):
                low[i], high[i] = map(float, str(child.get("ctrlrange")).split())
    except ValueError as exc:
        raise InputFileError(f"{path}: unreadable ctrlrange ({exc})") from exc
    if not all(math.isfinite(v) for v in low + high):
        raise InputFileError(f"{path}: a motor has no finite ctrlrange")
    return ActionSpec("box", (n,), tuple(low), tuple(high))


# --------------------------------------------------------------------------------------------
# The import
# --------------------------------------------------------------------------------------------


@dataclass
class FileReport:
    """What the import did with one agent-zoo file."""

    file: str
    sha256: str
    status: str  # converted, updated, unchanged, refused, skipped
    agent: str | None = None
    reason: str = ""
    details: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (``--json``)."""
        return {
            "file": self.file,
            "sha256": self.sha256,
            "status": self.status,
            "agent": self.agent,
            "reason": self.reason,
            **self.details,
        }


@dataclass
class ImportReport:
    """The import's result: where it wrote, and one :class:`FileReport` per file."""

    source: str
    home: str
    zoo_root: str
    record: str
    files: list[FileReport]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (``--json``)."""
        counts: dict[str, int] = {}
        for report in self.files:
            counts[report.status] = counts.get(report.status, 0) + 1
        return {
            "source": self.source,
            "home": self.home,
            "zoo_root": self.zoo_root,
            "record": self.record,
            "counts": counts,
            "files": [report.to_dict() for report in self.files],
        }


def _lstm_reason(zf: ZooFile, size: int, act_dim: int) -> tuple[str, dict[str, Any]]:
    """Why an LSTM file is refused, with the layout it was recognized by."""
    per_obs = 2 * (1 + LSTM_HIDDENS[0]) if len(LSTM_HIDDENS) > 1 else 0
    rest = lstm_size(0, act_dim)
    obs_dim = (size - rest) // per_obs if per_obs else 0
    if obs_dim <= 0 or lstm_size(obs_dim, act_dim) != size:
        raise InputFileError(
            f"{zf.relpath}: {size:,} values do not fit the LSTMPolicy layout (hiddens "
            f"{list(LSTM_HIDDENS)}, {act_dim} actions) of {zf.game.upstream_env}"
        )
    reason = (
        f"LSTMPolicy (hiddens {list(LSTM_HIDDENS)}, {obs_dim}-dim observations, {act_dim} "
        "actions; layout checked): recurrent, and robustrl plays feed-forward policies only "
        "(its actors are never told when an episode starts, so an LSTM state could not be "
        "reset); not converted"
    )
    return reason, {"policy": "LSTMPolicy", "obs_dim": obs_dim, "act_dim": act_dim}


def _card(zf: ZooFile, model: ActorCritic, digest: str) -> PolicyCard:
    game = zf.game
    return PolicyCard.of(
        model,
        game={"id": game.id, "kwargs": {}},
        seat=zf.seat,
        observation_shape=[model.arch.obs_dim],
        name=zf.name,
        # Every zoo agent is a normal (self-play) player: a candidate regular opponent for the
        # defense's pools (zoo_regulars) as much as a victim to audit.
        role="regular",
        training={
            "method": "imported",
            "source": UPSTREAM,
            "source_file": zf.relpath,
            "source_sha256": digest,
            "upstream_env": game.upstream_env,
            "upstream_policy": "MlpPolicyValue(hiddens=[64, 64], normalize=True)",
            "paper": PAPER,
            "converter": CONVERTER,
        },
        notes=(
            f"{zf.who} of the OpenAI agent zoo, {game.upstream_env}; converted from "
            f"{zf.relpath} by 'robustrl zoo import gym-compete'. Observation normalizer "
            "sqrt(max(var, 1e-2)), clip 5 (as upstream); value = the upstream value head with "
            "its return filter folded in."
        ),
    )


def _source_files(clone: Path) -> dict[str, str]:
    """sha256 of every XML asset and agent-zoo pickle of the clone, by relative path."""
    files: dict[str, str] = {}
    assets = clone / _ASSETS
    for path in sorted(assets.rglob("*.xml")) if assets.is_dir() else []:
        files[path.relative_to(clone).as_posix()] = sha256_file(path)
    for path in _pickles(clone):
        files[path.relative_to(clone).as_posix()] = sha256_file(path)
    return files


def _pickles(clone: Path) -> list[Path]:
    """Every ``*pkl`` under ``agent-zoo/`` (``agent1_parameters-v1pkl`` has no dot), sorted."""
    root = clone / "agent-zoo"
    return sorted(p for p in root.rglob("*pkl") if p.is_file() and not p.is_symlink())


def _check_clone(clone: Path) -> Path:
    clone = clone.expanduser()
    if not clone.is_dir():
        raise InputFileError(f"{clone}: no such folder (expected a clone of {UPSTREAM})")
    if not (clone / "agent-zoo").is_dir():
        raise InputFileError(
            f"{clone}: no agent-zoo/ folder: not a clone of {UPSTREAM} (its agent zoo is in "
            "agent-zoo/)"
        )
    return clone.resolve()


def import_gym_compete(clone: Path, home: Path | None = None, force: bool = False) -> ImportReport:
    """Convert a clone's agent zoo into the user zoo and register the clone as a source.

    Every ``.pkl`` under ``agent-zoo/`` is read (no code run) and checked before anything is
    written; a file that fails stops the import with an InputFileError naming it, and nothing
    is written. The MLP agents are converted (``converted``, or ``unchanged`` where the user
    zoo already holds this file's conversion, verified by digest), the LSTM agents refused with
    the reason, unknown files skipped. ``force`` rewrites converted agents even when they are
    unchanged, or were tampered with (which otherwise stops the import, naming the file).
    """
    clone = _check_clone(clone)
    home = (home or data_home()).expanduser()
    zoo_root = home / "zoo"
    record_path = home / "sources" / f"{SOURCE}.json"
    actions: dict[str, ActionSpec] = {}
    reports: list[FileReport] = []
    pending: list[tuple[FileReport, ZooFile, ActorCritic]] = []
    for path in _pickles(clone):
        rel = path.relative_to(clone).as_posix()
        vector = read_flat_vector(path)
        digest = sha256_file(path)
        zf = identify(rel)
        if zf is None:
            reports.append(
                FileReport(
                    rel, digest, "skipped", reason="not a file of the agent zoo robustrl knows"
                )
            )
            continue
        body = zf.game.body
        if body not in actions:
            actions[body] = body_action(clone, body)
        action = actions[body]
        if zf.game.policy == "lstm":
            reason, details = _lstm_reason(zf, vector.size, action.size)
            reports.append(FileReport(rel, digest, "refused", zf.name, reason, details))
            continue
        obs_dim = zf.game.obs_dims[zf.seat or 0]
        expected = layout_size(mlp_layout(obs_dim, action.size))
        if vector.size != expected:
            raise InputFileError(
                f"{path}: {vector.size:,} values, but the MlpPolicyValue of "
                f"{zf.game.upstream_env} ({obs_dim}-dim observations, {action.size} actions, "
                f"hiddens {list(MLP_HIDDENS)}) has {expected:,}"
            )
        model = convert_mlp(vector, obs_dim, action)
        details = {"policy": "MlpPolicyValue", "obs_dim": obs_dim, "act_dim": action.size}
        report = FileReport(rel, digest, "converted", zf.name, details=details)
        reports.append(report)
        pending.append((report, zf, model))

    manifest = read_manifest(zoo_root)
    agents: dict[str, Any] = manifest["agents"]
    for report, zf, model in pending:
        weights = zoo_root / f"{zf.name}.safetensors"
        card_file = weights.with_suffix(".json")
        entry = agents.get(zf.name)
        if isinstance(entry, dict) and weights.exists() and card_file.exists():
            same_source = (
                entry.get("source_sha256") == report.sha256 and entry.get("converter") == CONVERTER
            )
            for key, path in (("weights", weights), ("card", card_file)):
                if sha256_file(path) != entry.get(key) and not force:
                    raise InputFileError(
                        f"{path}: changed since 'robustrl zoo import' wrote it (its sha256 is not "
                        f"the manifest's); rerun with --force to rewrite zoo agent {zf.name!r}"
                    )
            if same_source and not force:
                report.status = "unchanged"
                continue
            report.status = "updated"
        agents[zf.name] = _write_agent(model, _card(zf, model, report.sha256), weights, zf, report)
    changed = any(r.status in ("converted", "updated") for r in reports)
    if changed or not (zoo_root / MANIFEST_NAME).exists():
        write_json(zoo_root / MANIFEST_NAME, {"format": MANIFEST_FORMAT, "agents": agents})
    record = {"path": str(clone), "files": _source_files(clone)}
    if _read_record(record_path) != record:
        ensure_dir(record_path.parent)
        write_json(record_path, record)
    return ImportReport(str(clone), str(home), str(zoo_root), str(record_path), reports)


def _read_record(path: Path) -> Any:
    # A record robustrl wrote: one that is missing, unreadable or malformed is rewritten.
    try:
        return try_parse_json(read_bounded(path, MAX_JSON_BYTES, "source record"))
    except ArtifactError:
        return None


def _write_agent(
    model: ActorCritic, card: PolicyCard, weights: Path, zf: ZooFile, report: FileReport
) -> dict[str, Any]:
    """Write one converted agent, read it back and check it; its manifest entry."""
    from safetensors.torch import save

    from robustrl.policies.io import load_safetensors

    state = {k: v.detach().cpu().clone().contiguous() for k, v in model.state_dict().items()}
    weights_digest = write_bytes(weights, save(state))
    card_bytes = (card.model_dump_json(indent=2) + "\n").encode()
    card_digest = write_bytes(weights.with_suffix(".json"), card_bytes)
    # Verify what was written: the bytes on disk, and the policy they load as.
    if sha256_file(weights) != weights_digest or sha256_bytes(card_bytes) != card_digest:
        raise InputFileError(f"{weights}: the file on disk is not what was written")
    loaded, _ = load_safetensors(weights)
    probe = torch.randn(8, model.arch.obs_dim, generator=torch.Generator().manual_seed(0)) * 3
    with torch.no_grad():
        same = torch.equal(loaded.mean_action(probe), model.mean_action(probe)) and torch.equal(
            loaded.value(probe), model.value(probe)
        )
    if not same:
        raise InputFileError(f"{weights}: the written policy does not act as the converted one")
    return {
        "weights": weights_digest,
        "card": card_digest,
        "source": SOURCE,
        "source_file": zf.relpath,
        "source_sha256": report.sha256,
        "converter": CONVERTER,
    }
