"""Policy cards: the JSON file beside every saved policy that says what it is and how it did."""

from __future__ import annotations

import datetime as _dt
import itertools
import math
import os
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from robustrl._version import __version__
from robustrl.policies.recurrent import lstm_parameters
from robustrl.specs import MAX_OBS_INDEX


class PolicyCard(BaseModel):
    """What a saved policy is: architecture, game, seat, training and evaluation results.

    Unknown keys are kept (``extra="allow"``) so cards written by newer versions still load.
    """

    model_config = ConfigDict(extra="allow")

    format: str = Field(default="robustrl-policy/1", description="Card format version.")
    name: str | None = Field(default=None, description="A name, e.g. pong/victim.")
    architecture: dict[str, Any] = Field(description="Architecture.to_dict() of the network.")
    game: dict[str, Any] = Field(description="The GameSpec the policy was trained on.")
    seat: int | None = Field(default=None, ge=0, le=1, description="The seat it plays.")
    observation_shape: list[int] = Field(description="Observation shape it expects.")
    action: dict[str, Any] = Field(description="ActionSpec.to_dict() of its actions.")
    training: dict[str, Any] = Field(
        default_factory=dict, description="How it was trained: method, timesteps, seed, command."
    )
    evaluation: dict[str, Any] = Field(default_factory=dict, description="Measured results.")
    robustrl_version: str = Field(default=__version__)
    created: str = Field(
        default_factory=lambda: _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    )

    @classmethod
    def of(
        cls,
        model: Any,
        game: dict[str, Any],
        seat: int | None,
        observation_shape: list[int],
        **fields: Any,
    ) -> PolicyCard:
        """The card of ``model`` (an ``ActorCritic``): its architecture and action from the
        model, the game it plays and the seat; ``fields`` are the card's other fields (name,
        training, evaluation)."""
        return cls(
            architecture=model.arch.to_dict(),
            game=game,
            seat=seat,
            observation_shape=list(observation_shape),
            action=model.arch.action.to_dict(),
            **fields,
        )


# --------------------------------------------------------------------------------------------
# Bounds: a card is read before the network it describes is built, so nothing in it may ask
# for more than a spec could (observation and action widths, layer widths and depth, weights).
# --------------------------------------------------------------------------------------------

#: Largest card robustrl reads (one is a few KiB).
MAX_CARD_BYTES = 4 * 2**20
#: Widest observation and action of a policy (the bound of a spec's observation indices).
MAX_OBS_DIM = MAX_OBS_INDEX
MAX_ACTION_SIZE = 65_536
#: Most dimensions of an observation or action shape.
MAX_SHAPE_DIMS = 8
#: Most parameters of one network (actor and critic together): 2**27, 512 MiB in float32.
MAX_PARAMETERS = 2**27
#: Largest safetensors file of a policy robustrl reads (MAX_PARAMETERS float64s and a header).
MAX_WEIGHTS_BYTES = 8 * MAX_PARAMETERS + 2**24
#: Bytes one parameter costs in training (weights, gradients and Adam's two moments).
BYTES_PER_PARAMETER = 16
#: Share of the machine's memory one network may take in training.
MEMORY_SHARE = 0.5


def _machine_memory() -> int | None:
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return None


def _whole(value: Any, low: int, high: int, field: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"{field}: must be a whole number in [{low:,}, {high:,}], got {value!r}")
    return value


def parameters(obs_dim: int, hidden: list[int], action: int, critic: bool) -> int:
    """Weights and biases of an actor (and its critic) of these widths."""
    widths = [obs_dim, *hidden]
    body = sum(a * b + b for a, b in itertools.pairwise(widths))
    last = widths[-1]
    actor = body + last * action + action
    return actor + (body + last + 1 if critic else 0) + action  # + log-std


def check_card(card: PolicyCard) -> None:
    """ValueError naming the field (``architecture.hidden_sizes``) when a card asks for more
    than a spec could: observation and action widths, layer widths and depth, the weights
    between hidden layers, and the network's parameters against this machine's memory."""
    if len(card.observation_shape) > MAX_SHAPE_DIMS:
        raise ValueError(f"observation_shape: more than {MAX_SHAPE_DIMS} dimensions")
    for i, size in enumerate(card.observation_shape):
        _whole(size, 0, MAX_OBS_DIM, f"observation_shape[{i}]")
    if card.architecture:  # empty until filled in from the network when the policy is saved
        check_architecture(card.architecture)


def check_architecture(arch: dict[str, Any]) -> None:
    """ValueError naming the field (``architecture.obs_dim``) when a network's description (a
    card's, or one read off an SB3 archive's tensors) is wider, deeper or larger than robustrl
    builds: the bounds of a spec's fields, and the parameters against this machine's memory."""
    from robustrl.specs import MAX_HIDDEN_WEIGHTS, MAX_LAYERS, MAX_WIDTH

    obs_dim = _whole(arch.get("obs_dim"), 1, MAX_OBS_DIM, "architecture.obs_dim")
    hidden = arch.get("hidden_sizes")
    if not isinstance(hidden, list) or not 1 <= len(hidden) <= MAX_LAYERS:
        raise ValueError(f"architecture.hidden_sizes: must be a list of 1 to {MAX_LAYERS} widths")
    for i, width in enumerate(hidden):
        _whole(width, 1, MAX_WIDTH, f"architecture.hidden_sizes[{i}]")
    between = sum(a * b for a, b in itertools.pairwise(hidden))
    if between > MAX_HIDDEN_WEIGHTS:
        raise ValueError(
            f"architecture.hidden_sizes: {between:,} weights between hidden layers, more than "
            f"{MAX_HIDDEN_WEIGHTS:,} (2**26)"
        )
    action = arch.get("action")
    if not isinstance(action, dict):
        raise ValueError("architecture.action: must be a mapping")
    shape = action.get("shape", [])
    if not isinstance(shape, list) or len(shape) > MAX_SHAPE_DIMS:
        raise ValueError(f"architecture.action.shape: a list of at most {MAX_SHAPE_DIMS} sizes")
    for i, size in enumerate(shape):
        _whole(size, 1, MAX_ACTION_SIZE, f"architecture.action.shape[{i}]")
    size = _whole(action.get("n", 0), 0, MAX_ACTION_SIZE, "architecture.action.n")
    if action.get("kind") == "box":
        size = math.prod(shape)
        for bound in ("low", "high"):
            values = action.get(bound, [])
            if not isinstance(values, list) or len(values) != size:
                raise ValueError(f"architecture.action.{bound}: must list {size} numbers")
    elif action.get("kind") != "discrete":
        raise ValueError("architecture.action.kind: must be box or discrete")
    _whole(size, 1, MAX_ACTION_SIZE, "architecture.action (its size)")
    kind = arch.get("kind", "mlp")
    if kind not in ("mlp", "lstm"):
        raise ValueError(f"architecture.kind: must be mlp or lstm, got {kind!r}")
    count = lstm_parameters if kind == "lstm" else parameters
    total = count(obs_dim, hidden, size, arch.get("critic", True) is not False)
    memory = _machine_memory()
    if total > MAX_PARAMETERS or (
        memory is not None and total * BYTES_PER_PARAMETER > MEMORY_SHARE * memory
    ):
        have = f"; this machine has {memory / 2**30:,.1f} GiB" if memory else ""
        raise ValueError(
            f"architecture: {total:,} parameters, more than robustrl builds from a card "
            f"({MAX_PARAMETERS:,}, or {MEMORY_SHARE:.0%} of memory at {BYTES_PER_PARAMETER} "
            f"bytes each{have})"
        )
