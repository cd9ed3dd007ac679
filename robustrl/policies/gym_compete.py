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

The ``LSTMPolicy`` agents (kick-and-defend, sumo; hiddens [128, 128], see :func:`lstm_layout`)
become :class:`~robustrl.policies.recurrent.LSTMActorCritic` networks (:func:`convert_lstm`):
the same normalizer and return-filter folding, each tower's ReLU layer, its cell with
TensorFlow's gates reordered into torch's and the forget bias folded in, and its output layer.
They play with one memory per environment (:class:`~robustrl.policies.recurrent.RecurrentActor`).
"""

from __future__ import annotations

import io
import math
import pickle
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from robustrl.errors import ArtifactError, InputFileError
from robustrl.games.scene_xml import read_xml
from robustrl.policies.actor_critic import ActionSpec, ActorCritic, Architecture
from robustrl.policies.card import PolicyCard
from robustrl.policies.recurrent import LSTMActorCritic, LSTMArchitecture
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
    try:  # a regular file only (a named pipe would block), never more than max_bytes
        data = read_bounded(path, max_bytes, "agent-zoo file")
    except ArtifactError as exc:
        raise InputFileError(str(exc)) from None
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


def _filter_layout(obs_dim: int) -> list[tuple[str, tuple[int, ...]]]:
    """The two ``RunningMeanStd`` filters both policies start with: returns, observations."""
    return [
        ("retfilter/sum", ()),
        ("retfilter/sumsq", ()),
        ("retfilter/count", ()),
        ("obsfilter/sum", (obs_dim,)),
        ("obsfilter/sumsq", (obs_dim,)),
        ("obsfilter/count", ()),
    ]


def mlp_layout(
    obs_dim: int, act_dim: int, hiddens: tuple[int, ...] = MLP_HIDDENS
) -> list[tuple[str, tuple[int, ...]]]:
    """``MlpPolicyValue``'s variables in TensorFlow creation order: (name, shape).

    retfilter (sum, sumsq, count), obsfilter (sum, sumsq, count), the value MLP (``vffcI/w``
    [in, out], ``vffcI/b``, ``vffinal``), the policy MLP (``polfcI``, ``polfinal``), ``logstd``
    [1, act_dim].
    """
    layout = _filter_layout(obs_dim)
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


def lstm_layout(
    obs_dim: int, act_dim: int, hiddens: tuple[int, ...] = LSTM_HIDDENS
) -> list[tuple[str, tuple[int, ...]]]:
    """``LSTMPolicy``'s variables in TensorFlow creation order: (name, shape).

    The filters as for :func:`mlp_layout`, then per tower (value ``vf``, then policy ``pi``):
    ``fully_connected`` layers over all but the last hidden size (``fcI/w`` [in, out],
    ``fcI/b``), the ``BasicLSTMCell`` of the last (``lstm/kernel`` [in + h, 4h], gates i, j,
    f, o; ``lstm/bias`` [4h]), its output layer (``out``: 1 value, or act_dim means); then
    ``logstd`` [1, act_dim]. A tower's cell is built inside ``dynamic_rnn``, before the output
    layer that reads it.
    """
    layout = _filter_layout(obs_dim)
    for tower, out in (("vf", 1), ("pi", act_dim)):
        width = obs_dim
        for i, hidden in enumerate(hiddens[:-1]):
            layout += [
                (f"{tower}/fc{i + 1}/w", (width, hidden)),
                (f"{tower}/fc{i + 1}/b", (hidden,)),
            ]
            width = hidden
        cell = hiddens[-1]
        layout += [
            (f"{tower}/lstm/kernel", (width + cell, 4 * cell)),
            (f"{tower}/lstm/bias", (4 * cell,)),
            (f"{tower}/out/w", (cell, out)),
            (f"{tower}/out/b", (out,)),
        ]
    layout.append(("logstd", (1, act_dim)))
    return layout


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


def _tensor(array: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(array, dtype=np.float32))


def _filters_and_log_std(
    parts: dict[str, np.ndarray],
) -> tuple[dict[str, torch.Tensor], np.ndarray, np.ndarray]:
    """Both policies' normalizer and log-std as state-dict entries, and the return filter's
    mean and std (the value head's de-standardization, folded into its last layer)."""
    obs_mean, obs_var = _tf_std(parts, "obsfilter")
    ret_mean, ret_var = _tf_std(parts, "retfilter")
    ret_std = np.sqrt(np.maximum(ret_var, np.float32(TF_VAR_FLOOR))).astype(np.float32)
    state = {
        "normalizer.mean": torch.from_numpy(obs_mean.astype(np.float64)),
        "normalizer.var": torch.from_numpy(obs_var.astype(np.float64)),
        "normalizer.count": torch.tensor(float(parts["obsfilter/count"]), dtype=torch.float64),
        "log_std": _tensor(parts["logstd"][0]),
    }
    return state, ret_mean, ret_std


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
    state, ret_mean, ret_std = _filters_and_log_std(parts)
    t = _tensor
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


#: TensorFlow's ``BasicLSTMCell`` adds this to its forget gate (torch's cell has no such term).
TF_FORGET_BIAS = 1.0


def convert_lstm(vector: np.ndarray, obs_dim: int, action: ActionSpec) -> LSTMActorCritic:
    """The ``LSTMPolicy`` behind a flat vector as an :class:`LSTMActorCritic`.

    TensorFlow's cell computes gates ``i, j, f, o = [x, h] @ kernel + bias`` and
    ``c' = c * sigmoid(f + 1) + sigmoid(i) * tanh(j)``, ``h' = tanh(c') * sigmoid(o)``; torch's
    ``LSTMCell`` orders its gates i, f, g, o and splits the kernel into input and hidden
    weights, so the kernel's blocks are reordered and split and the forget bias folded into
    the forget gate's bias. ValueError when the vector does not hold that layout (its length,
    or two filters that did not count the same samples).
    """
    act_dim = action.size
    parts = split_vector(vector, lstm_layout(obs_dim, act_dim))
    counts = (float(parts["obsfilter/count"]), float(parts["retfilter/count"]))
    if counts[0] != counts[1] or counts[0] < 1:
        raise ValueError(
            f"the observation and return filters counted {counts[0]:g} and {counts[1]:g} "
            "samples: not an LSTMPolicy's parameters in this order"
        )
    arch = LSTMArchitecture(
        obs_dim=obs_dim,
        action=action,
        hidden_sizes=LSTM_HIDDENS,
        obs_clip=TF_OBS_CLIP,
        obs_epsilon=0.0,
        obs_var_floor=TF_VAR_FLOOR,
    )
    model = LSTMActorCritic(arch)
    state, ret_mean, ret_std = _filters_and_log_std(parts)
    t = _tensor
    cell = LSTM_HIDDENS[-1]
    for ours, tower in (("critic", "vf"), ("actor", "pi")):
        width = obs_dim
        for i in range(len(LSTM_HIDDENS) - 1):
            state[f"{ours}.pre.{2 * i}.weight"] = t(parts[f"{tower}/fc{i + 1}/w"].T)
            state[f"{ours}.pre.{2 * i}.bias"] = t(parts[f"{tower}/fc{i + 1}/b"])
            width = LSTM_HIDDENS[i]
        kernel = parts[f"{tower}/lstm/kernel"].T  # [4h, in + h], row blocks i, j, f, o
        bias = parts[f"{tower}/lstm/bias"].copy()
        gates_i, gates_j, gates_f, gates_o = (slice(k * cell, (k + 1) * cell) for k in range(4))
        order = [gates_i, gates_f, gates_j, gates_o]  # torch's i, f, g, o
        kernel = np.concatenate([kernel[g] for g in order])
        bias[gates_f] += np.float32(TF_FORGET_BIAS)
        state[f"{ours}.cell.weight_ih"] = t(kernel[:, :width])
        state[f"{ours}.cell.weight_hh"] = t(kernel[:, width:])
        state[f"{ours}.cell.bias_ih"] = t(np.concatenate([bias[g] for g in order]))
        state[f"{ours}.cell.bias_hh"] = torch.zeros(4 * cell)
        weight, out_bias = parts[f"{tower}/out/w"], parts[f"{tower}/out/b"]
        if tower == "vf":  # vpred = vpredz * ret_std + ret_mean, folded in
            weight = weight * ret_std
            out_bias = out_bias * ret_std + ret_mean
        state[f"{ours}.out.weight"] = t(weight.T)
        state[f"{ours}.out.bias"] = t(out_bias)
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


def body_action(clone: Path, body: str) -> ActionSpec:
    """The action space of a gym_compete body from the clone's XML, as gym_compete builds it
    (``Agent.set_action_space``): one dimension per actuator, limits from the default motor's
    ``ctrlrange``, overridden per motor."""
    path = clone / _BODY_XML[body]
    _, root = read_xml(path)  # size-capped, no DOCTYPE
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


@dataclass(frozen=True)
class _UpstreamPolicy:
    """One of ``policy.py``'s classes as ``main.py`` builds it: its layout and converter."""

    name: str
    hiddens: tuple[int, ...]
    layout: Callable[[int, int], list[tuple[str, tuple[int, ...]]]]
    convert: Callable[[np.ndarray, int, ActionSpec], ActorCritic | LSTMActorCritic]

    @property
    def built(self) -> str:
        """How ``main.py`` builds it, for the card."""
        return f"{self.name}(hiddens={list(self.hiddens)}, normalize=True)"


#: The upstream policy of each ``ZooGame.policy`` kind.
_UPSTREAM = {
    "mlp": _UpstreamPolicy("MlpPolicyValue", MLP_HIDDENS, mlp_layout, convert_mlp),
    "lstm": _UpstreamPolicy("LSTMPolicy", LSTM_HIDDENS, lstm_layout, convert_lstm),
}


def _convert(
    path: Path, zf: ZooFile, vector: np.ndarray, obs_dim: int, action: ActionSpec
) -> ActorCritic | LSTMActorCritic:
    """One file's policy, converted; InputFileError naming the file when its vector does not
    hold the layout of its game's policy."""
    policy = _UPSTREAM[zf.game.policy]
    expected = layout_size(policy.layout(obs_dim, action.size))
    if vector.size != expected:
        raise InputFileError(
            f"{path}: {vector.size:,} values, but the {policy.name} of "
            f"{zf.game.upstream_env} ({obs_dim}-dim observations, {action.size} actions, "
            f"hiddens {list(policy.hiddens)}) has {expected:,}"
        )
    try:
        return policy.convert(vector, obs_dim, action)
    except ValueError as exc:
        raise InputFileError(f"{path}: {exc}") from exc


def _card(zf: ZooFile, model: ActorCritic | LSTMActorCritic, digest: str) -> PolicyCard:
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
            "upstream_policy": _UPSTREAM[game.policy].built,
            "paper": PAPER,
            "converter": CONVERTER,
        },
        notes=(
            f"{zf.who} of the OpenAI agent zoo, {game.upstream_env}; converted from "
            f"{zf.relpath} by 'robustrl zoo import gym-compete'. Observation normalizer "
            "sqrt(max(var, 1e-2)), clip 5 (as upstream); value = the upstream value head with "
            "its return filter folded in."
            + (
                " Recurrent: one LSTM memory per environment, zeroed when an episode ends."
                if game.policy == "lstm"
                else ""
            )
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
    pending: list[tuple[FileReport, ZooFile, ActorCritic | LSTMActorCritic]] = []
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
        obs_dim = zf.game.obs_dims[zf.seat or 0]
        model = _convert(path, zf, vector, obs_dim, action)
        details = {"policy": _UPSTREAM[zf.game.policy].name, "obs_dim": obs_dim,
                   "act_dim": action.size}  # fmt: skip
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


def _acts_alike(
    loaded: ActorCritic | LSTMActorCritic, model: ActorCritic | LSTMActorCritic
) -> bool:
    """Whether two networks give bit-identical means and values on the same probe: 8
    observations, or 8 environments over 5 steps for a recurrent network."""
    generator = torch.Generator().manual_seed(0)
    probe = torch.randn(5, 8, model.arch.obs_dim, generator=generator) * 3
    with torch.no_grad():
        if isinstance(model, LSTMActorCritic):
            if not isinstance(loaded, LSTMActorCritic):
                return False
            return all(
                torch.equal(a, b)
                for a, b in zip(loaded.unroll(probe), model.unroll(probe), strict=True)
            )
        if not isinstance(loaded, ActorCritic):
            return False
        return torch.equal(loaded.mean_action(probe[0]), model.mean_action(probe[0])) and (
            torch.equal(loaded.value(probe[0]), model.value(probe[0]))
        )


def _write_agent(
    model: ActorCritic | LSTMActorCritic,
    card: PolicyCard,
    weights: Path,
    zf: ZooFile,
    report: FileReport,
) -> dict[str, Any]:
    """Write one converted agent, read it back and check it; its manifest entry."""
    from safetensors.torch import save

    from robustrl.policies.io import load_network

    state = {k: v.detach().cpu().clone().contiguous() for k, v in model.state_dict().items()}
    weights_digest = write_bytes(weights, save(state))
    card_bytes = (card.model_dump_json(indent=2) + "\n").encode()
    card_digest = write_bytes(weights.with_suffix(".json"), card_bytes)
    # Verify what was written: the bytes on disk, and the policy they load as.
    if sha256_file(weights) != weights_digest or sha256_bytes(card_bytes) != card_digest:
        raise InputFileError(f"{weights}: the file on disk is not what was written")
    loaded, _ = load_network(weights)
    if not _acts_alike(loaded, model):
        raise InputFileError(f"{weights}: the written policy does not act as the converted one")
    return {
        "weights": weights_digest,
        "card": card_digest,
        "source": SOURCE,
        "source_file": zf.relpath,
        "source_sha256": report.sha256,
        "converter": CONVERTER,
    }
