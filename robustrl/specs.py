"""Typed specifications of everything robustrl runs: games, policies, victims, attacks, defenses,
evaluations, executors, reports and whole audits.

Every model forbids unknown keys, so a typo in a recipe is an error rather than a silently ignored
setting. Every field carries a description; the JSON Schemas in ``schemas/`` are generated from
these models (``robustrl schema --out schemas``), so editors can complete and check recipe files.

Numbers are read strictly and bounded: integers must be integers (``true``, ``1.0`` and ``"5"``
are errors), floats must be finite numbers (``.inf``, ``.nan`` and ``"inf"`` are errors), and every
number has a lower and an upper bound, so that a value that validates also runs (no value that
passes here can exhaust memory or overflow a seed). External games and code-running policy formats
need ``trust: true`` on the reference, or ``trust=True`` from :func:`robustrl.specio.load_spec`.

Defaults are those of the ``quick`` profile, sized so that an audit of the built-in pong victim
runs on a laptop. The ``paper`` profile (see :mod:`robustrl.profiles`) swaps in the budgets of Wu
et al. 2021. New fields are only ever added with defaults, so files written today keep loading.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
from collections import Counter
from collections.abc import Iterable
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, TypeGuard, get_args

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    RootModel,
    Strict,
    Tag,
    TypeAdapter,
    ValidationInfo,
    field_validator,
    model_serializer,
    model_validator,
)

#: Games implemented inside robustrl. Anything else must be an import path ``module:factory``.
BUILTIN_GAMES: tuple[str, ...] = (
    "pong",
    "you_shall_not_pass",
    "sumo",
    # Built at run time from the user's clone of openai/multiagent-competition.
    "gym_compete/you_shall_not_pass",
    "gym_compete/run_to_goal_humans",
    "gym_compete/run_to_goal_ants",
    "gym_compete/sumo_humans",
    "gym_compete/sumo_ants",
    "gym_compete/kick_and_defend",
)

_IMPORT_PATH = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_][\w.]*")
# Each part of a zoo name starts with a letter or digit, so no part is '.' or '..'.
_ZOO_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*(/[A-Za-z0-9][A-Za-z0-9_.-]*)+")
_PICKLE_SUFFIXES = (".pkl", ".pickle", ".pth", ".joblib")
#: The board games' search players, ``minimax-D`` (``robustrl.games.scripted`` builds them and
#: bounds D per game: connect four 4, tic-tac-toe 9).
MINIMAX_POLICIES: tuple[str, ...] = tuple(f"minimax-{depth}" for depth in range(1, 10))
#: Scripted players that play only when a spec names them (``robustrl.games.scripted``).
NAMED_ONLY_POLICIES: tuple[str, ...] = (*MINIMAX_POLICIES, "interceptor")
#: Scripted players that need no weights; valid wherever an opponent policy is expected
#: (``robustrl.games.scripted`` builds them; a test checks the two lists agree).
SCRIPTED_POLICIES: tuple[str, ...] = ("random", "tracker", "passive", *NAMED_ONLY_POLICIES)

PolicyKind = Literal[
    "zoo", "safetensors", "torchscript", "sb3", "python", "pickle", "scripted", "mixture"
]

#: The key of the validation context that trusts every reference in a spec (``--trust``).
TRUST_CONTEXT_KEY = "trust"

# --------------------------------------------------------------------------------------------
# Strict, bounded numbers
# --------------------------------------------------------------------------------------------

#: An integer and nothing else: no bool, no float (not even 1.0), no string.
StrictInt = Annotated[int, Strict()]
#: A finite number: int or float, no bool, no string (inf and NaN are refused by the models).
StrictFloat = Annotated[float, Strict()]
#: true or false, nothing else (no 1, no "yes").
StrictBool = Annotated[bool, Strict()]

#: Largest seed of any kind (training seeds, evaluation seeds). Every seed robustrl derives stays
#: far below torch's and numpy's 64-bit limits: seed + seeds, seed * 1000 + round (the defense),
#: evaluation.seed + 99_991 and the other small evaluation offsets.
MAX_SEED = 2**31 - 1
#: Most training seeds of one attack or defense mix.
MAX_SEEDS = 1_000
#: Most environment steps of one training run (1e11: years of CPU time, but not an overflow).
MAX_TIMESTEPS = 10**11
MAX_NUM_ENVS = 65_536
MAX_NUM_STEPS = 100_000
#: Most samples in one PPO rollout (num_envs * num_steps); the buffers hold all of them.
MAX_ROLLOUT = 2**24
MAX_EPOCHS = 1_000
#: Hidden layers of an MLP: widths, depth, and weights between hidden layers (sum of the products
#: of consecutive widths). Width and depth alone would allow 16 layers of 16,384 (4e9 weights,
#: tens of GB with Adam's state), so the weights between hidden layers are bounded too:
#: 2**26 (67M, 256 MiB in float32 per network), e.g. [16384, 4096] or 16 layers of 2048.
MAX_WIDTH = 16_384
MAX_LAYERS = 16
MAX_HIDDEN_WEIGHTS = 2**26
#: Weight of a loss term or a margin: far above any useful value, far below overflow.
MAX_COEF = 1e3
MAX_EPISODES = 10**6
MAX_BOOTSTRAP = 10**6
MAX_REPLAY_ROLLOUTS = 64
MAX_WARMUP_ROLLOUTS = 100_000
#: Most transitions the guided attack's surrogate replay keeps (replay_rollouts * rollout).
MAX_REPLAY_SAMPLES = 2**26
MAX_EXPLAINER_SAMPLES = 1_024
MAX_ROUNDS = 100
MAX_WARMUP_STEPS = 10**10
MAX_WORKERS = 4_096
#: Largest index of an observation slice.
MAX_OBS_INDEX = 10**7
#: Most entries of the lists whose entries each cost work at validation or run time.
MAX_ATTACKS = 64
MAX_MIXES = 101
MAX_POLICIES = 64
MAX_SLICES = 256

#: Attack names (and labels) name folders of the run directory: a safe slug, nothing else.
NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$"
MAX_NAME_LENGTH = 64
_NAME = re.compile(NAME_PATTERN[1:-1])


def _short(value: Any, limit: int = 60) -> str:
    """``repr(value)``, cut to ``limit`` characters."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def check_name(value: str, what: str) -> str:
    """``value`` if it is a safe folder name (see :data:`NAME_PATTERN`), else ValueError."""
    if len(value) <= MAX_NAME_LENGTH and _NAME.fullmatch(value) and ".." not in value:
        return value
    raise ValueError(
        f"{what} {_short(value)} is not a safe name ({len(value)} characters): it names a folder "
        f"of the run directory, so it must have 1 to {MAX_NAME_LENGTH} characters matching "
        f"{NAME_PATTERN} (letters, digits and _ . + -, starting with a letter or digit) "
        "and no '..'"
    )


def _check_hidden(value: list[int]) -> list[int]:
    """Hidden widths whose weights between hidden layers stay within MAX_HIDDEN_WEIGHTS."""
    weights = sum(a * b for a, b in itertools.pairwise(value))
    if weights > MAX_HIDDEN_WEIGHTS:
        raise ValueError(
            f"layers {value} have {weights:,} weights between hidden layers, more than "
            f"{MAX_HIDDEN_WEIGHTS:,} (2**26); use narrower or fewer layers"
        )
    return value


def _trusted(info: ValidationInfo) -> bool:
    """Whether the validation context trusts every reference (``load_spec(trust=True)``)."""
    context = info.context
    return isinstance(context, dict) and context.get(TRUST_CONTEXT_KEY) is True


Width = Annotated[int, Strict(), Field(ge=1, le=MAX_WIDTH)]
Probability = Annotated[float, Strict(), Field(ge=0, le=1)]
ObsIndex = Annotated[int, Strict(), Field(ge=0, le=MAX_OBS_INDEX)]
Slices = Annotated[dict[str, tuple[ObsIndex, ObsIndex]], Field(max_length=MAX_SLICES)]


def _slices_form(value: Any) -> str:
    return "per_seat" if isinstance(value, list) else "mapping"


#: Tags of the two forms of ``obs_slices``; error paths leave them out (see specio).
SLICES_TAGS: tuple[str, ...] = ("mapping", "per_seat")
ObsSlices = Annotated[
    Annotated[Slices, Tag("mapping")] | Annotated[list[Slices], Tag("per_seat")],
    Discriminator(_slices_form),
]


class StrictModel(BaseModel):
    """Base of every spec: unknown keys are errors, numbers are finite, assignments validated."""

    model_config = ConfigDict(
        extra="forbid",
        validate_assignment=True,
        use_attribute_docstrings=True,
        allow_inf_nan=False,
    )

    #: Fields added after a release -> the value that reproduces exactly what happened before
    #: they existed: at that value a field is left out of :meth:`digest`, so a run made before
    #: it was added keeps its job keys (whatever the field's default is now).
    digest_neutral: ClassVar[dict[str, Any]] = {}

    def digest(self) -> str:
        """Content hash of this spec (sha256 of its canonical JSON), used to key artifacts."""
        data = self.model_dump(mode="json")
        for name, before in self.digest_neutral.items():
            if getattr(self, name) == before:
                data.pop(name, None)
        payload = json.dumps(data, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(payload.encode()).hexdigest()


def _accept_string_in_schema(schema: dict[str, Any], description: str) -> dict[str, Any]:
    """JSON Schema for a model that may also be written as a bare string."""
    return {"anyOf": [{"type": "string", "description": description}, schema]}


# --------------------------------------------------------------------------------------------
# Game and policy references
# --------------------------------------------------------------------------------------------


#: The render modes a game may be built with: frames as arrays, never a window.
HEADLESS_RENDER_MODES = ("rgb_array",)
#: PettingZoo classic games without chance (module names without their version suffix).
CHANCE_FREE_GAMES = frozenset({"connect_four", "tictactoe", "chess", "go"})


class GameSpec(StrictModel):
    """A two-player game: a built-in id or an external PettingZoo environment by import path.

    May be written as a bare string: ``game: pong`` is ``game: {id: pong}``. An external game is
    code that robustrl imports and calls, so it needs ``trust: true`` (or ``--trust`` on the
    command line); validation itself never imports it.
    """

    id: str = Field(
        description=(
            "A built-in game (pong, you_shall_not_pass, sumo) or an import path "
            "'module:factory' of a two-player PettingZoo environment, e.g. "
            "'mpe2.simple_push_v3:parallel_env' (which needs trust: true)."
        ),
        examples=["pong", "you_shall_not_pass", "mpe2.simple_push_v3:parallel_env"],
    )
    kwargs: dict[str, Any] = Field(
        default_factory=dict,
        description=(
            "Keyword arguments of the game's constructor, e.g. {body: ant} for the MuJoCo games "
            "or {continuous_actions: true} for an MPE environment."
        ),
    )
    trust: StrictBool = Field(
        default=False,
        description=(
            "Allow an external game: robustrl imports the module and calls the factory, which "
            "runs its code. Required for every import path; only set it for code you wrote or "
            "reviewed."
        ),
    )
    obs_slices: ObsSlices | None = Field(
        default=None,
        description=(
            "For external games only: named half-open index ranges [start, stop) of each seat's "
            "observation, e.g. {opponent: [4, 8]}, or a list of two such mappings, one per seat, "
            "for games whose seats observe different vectors; 0 <= start < stop <= 10,000,000. "
            "The guided attack weights the victim features named 'opponent'. Without it an "
            "external game has one slice, 'all'."
        ),
    )
    illegal_moves: Literal["count", "error"] = Field(
        default="count",
        description=(
            "Games with an action mask (turn-based board games): 'count' plays a move against "
            "the mover's mask as the game's rules decide (PettingZoo's classic games: the mover "
            "loses) and counts it in every evaluation and the report; 'error' stops at the first "
            "such move with an error naming the seat."
        ),
    )

    # Added with illegal-move counting: a game at the default dumps exactly as before.
    digest_neutral: ClassVar[dict[str, Any]] = {"illegal_moves": "count"}

    @model_serializer(mode="wrap")
    def _omit_counted(self, handler: Any) -> Any:
        data = handler(self)
        if isinstance(data, dict) and data.get("illegal_moves") == "count":
            del data["illegal_moves"]
        return data

    @property
    def chance_free(self) -> bool:
        """Whether the game has no chance at all (PettingZoo's connect four, tic-tac-toe, chess
        and go): with both players deterministic, every episode is the same episode."""
        module = self.id.partition(":")[0]
        return (
            module.startswith("pettingzoo.classic.")
            and module.rsplit(".", 1)[-1].rsplit("_v", 1)[0] in CHANCE_FREE_GAMES
        )

    def slices_for(self, seat: int) -> dict[str, tuple[int, int]] | None:
        """The named slices of one seat's observation (None: the game's own layout)."""
        if isinstance(self.obs_slices, list):
            return self.obs_slices[seat]
        return self.obs_slices

    @model_validator(mode="before")
    @classmethod
    def _from_string(cls, value: Any, info: ValidationInfo) -> Any:
        value = {"id": value} if isinstance(value, str) else value
        # A trusting context (--trust) writes trust: true into the data, so that the dumped
        # spec validates again later without the context.
        if (
            isinstance(value, dict)
            and _trusted(info)
            and isinstance(value.get("id"), str)
            and value["id"] not in BUILTIN_GAMES
        ):
            value = {**value, "trust": True}
        return value

    @classmethod
    def __get_pydantic_json_schema__(cls, core_schema: Any, handler: Any) -> dict[str, Any]:
        return _accept_string_in_schema(handler(core_schema), "A game id or import path.")

    @field_validator("id")
    @classmethod
    def _known_game(cls, value: str) -> str:
        if value in BUILTIN_GAMES or _IMPORT_PATH.fullmatch(value):
            return value
        raise ValueError(
            f"unknown game {_short(value)}: expected one of {', '.join(BUILTIN_GAMES)} "
            "or an import path 'module:factory'"
        )

    @field_validator("obs_slices")
    @classmethod
    def _valid_slices(cls, value: Any) -> Any:
        per_seat = value if isinstance(value, list) else [value or {}]
        if isinstance(value, list) and len(value) != 2:
            raise ValueError(f"a list of slices needs one mapping per seat (2), got {len(value)}")
        for mapping in per_seat:
            for name, (start, stop) in mapping.items():
                if not 0 <= start < stop:
                    raise ValueError(
                        f"slice {_short(name)} must satisfy 0 <= start < stop, got {start}..{stop}"
                    )
        return value

    @model_validator(mode="after")
    def _slices_only_for_external(self) -> GameSpec:
        if self.obs_slices is not None and self.is_builtin:
            raise ValueError(
                "obs_slices is only for external games; built-in games declare their layout"
            )
        return self

    @model_validator(mode="after")
    def _headless(self) -> GameSpec:
        # robustrl plays in worker processes without a display: a window (human) cannot open
        # there (pygame fails deep inside the game), and text modes (ansi) print into the logs.
        mode = self.kwargs.get("render_mode")
        if mode is not None and mode not in HEADLESS_RENDER_MODES:
            raise ValueError(
                f"kwargs.render_mode: {_short(mode)} would render for a person (a window or "
                "text on the terminal), which robustrl cannot do: it plays headless, in worker "
                f"processes; use {', '.join(map(repr, HEADLESS_RENDER_MODES))} (the report's "
                "filmstrip frames) or leave render_mode out"
            )
        return self

    @model_validator(mode="after")
    def _needs_trust(self) -> GameSpec:
        if not self.is_builtin and not self.trust:
            raise ValueError(
                f"{self.id!r} is an import path: robustrl would import and call it, which runs "
                "its code; set 'trust: true' on the game ({id: ..., trust: true}) or pass "
                "--trust, only for code you wrote or reviewed"
            )
        return self

    @property
    def is_builtin(self) -> bool:
        """True for a game implemented inside robustrl."""
        return self.id in BUILTIN_GAMES


class PolicyRef(StrictModel):
    """Where a policy comes from. May be written as a bare string: ``policy: zoo:pong/victim``.

    Forms of ``ref``: ``zoo:NAME`` (shipped with robustrl), ``PATH.safetensors`` (with its
    ``PATH.json`` card beside it), ``PATH.pt`` (TorchScript), ``sb3:PATH.zip`` (Stable-Baselines3),
    ``python:module:callable`` (arbitrary code, trusted only), or a scripted player (``random``,
    ``tracker``, ``passive``, pong's ``interceptor``, or ``minimax-D``: connect four's, D from 1
    to 4, or tic-tac-toe's, 1 to 9). Relative paths are resolved against the spec file's
    folder. Pickle-based formats and Python entry points run code from the file: they need
    ``trust: true``.
    """

    ref: str = Field(
        description=(
            "zoo:NAME, PATH.safetensors, PATH.pt (TorchScript), sb3:PATH.zip, "
            "python:module:callable, or a scripted player (random, tracker, passive, pong's "
            "interceptor, or minimax-D: connect four's, D from 1 to 4, or tic-tac-toe's, 1 to 9)."
        ),
        examples=["zoo:pong/victim", "runs/pong/defense/victim.safetensors", "sb3:agent.zip"],
    )
    trust: StrictBool = Field(
        default=False,
        description=(
            "Allow formats that execute code from the source (python: entry points, pickle). "
            "Only set it for files you made yourself."
        ),
    )
    observation: Literal["auto", "robustrl", "pettingzoo"] | list[ObsIndex] = Field(
        default="auto",
        description=(
            "The observation convention the policy was trained on (SB3, TorchScript and "
            "python: policies): 'robustrl' (robustrl's layout), 'pettingzoo' (PettingZoo's "
            "observation entry flattened as NumPy and SB3 flatten it, without the action mask), "
            "a list of indices into robustrl's observation, or 'auto' (an SB3 zip's recorded "
            "observation shape decides; otherwise robustrl's layout)."
        ),
        max_length=100_000,
    )

    python_path: str | None = Field(
        default=None,
        description=(
            "python: policies only: a folder searched first for the module. Set automatically "
            "to the spec file's folder when the module lies beside the spec."
        ),
        max_length=4096,
    )

    # Added with observation conventions: a reference at the defaults dumps exactly as before,
    # so job keys and manifests made before they existed stay.
    digest_neutral: ClassVar[dict[str, Any]] = {"observation": "auto", "python_path": None}

    @model_serializer(mode="wrap")
    def _omit_defaults(self, handler: Any) -> Any:
        data = handler(self)
        if isinstance(data, dict):
            if data.get("observation") == "auto":
                del data["observation"]
            if "python_path" in data and data["python_path"] is None:
                del data["python_path"]
        return data

    @model_validator(mode="before")
    @classmethod
    def _from_string(cls, value: Any, info: ValidationInfo) -> Any:
        value = {"ref": value} if isinstance(value, str) else value
        value = _beside_spec(value, info)
        # A trusting context (--trust) writes trust: true into the data, as for games.
        if isinstance(value, dict) and _trusted(info) and isinstance(value.get("ref"), str):
            try:
                kind = policy_kind(value["ref"].strip())
            except ValueError:
                return value  # the field validator reports it
            if kind in ("python", "pickle"):
                value = {**value, "trust": True}
        return value

    @classmethod
    def __get_pydantic_json_schema__(cls, core_schema: Any, handler: Any) -> dict[str, Any]:
        return _accept_string_in_schema(
            handler(core_schema), "A policy reference, e.g. zoo:pong/victim."
        )

    @field_validator("ref")
    @classmethod
    def _parse_ref(cls, value: str, info: ValidationInfo) -> str:
        value = value.strip()
        kind = policy_kind(value)
        if kind == "zoo" and not _ZOO_NAME.fullmatch(value[4:]):
            raise ValueError(f"zoo reference {_short(value)} must look like zoo:GAME/NAME")
        if kind == "python" and not _IMPORT_PATH.fullmatch(value[7:]):
            raise ValueError(
                f"python reference {_short(value)} must look like python:module:callable"
            )
        if kind in ("safetensors", "torchscript", "sb3", "pickle", "mixture"):
            prefix = "sb3:" if kind == "sb3" else ""
            path = Path(value[len(prefix) :]).expanduser()
            base = (info.context or {}).get("base_dir")
            if base is not None and not path.is_absolute():
                path = Path(base) / path
                value = prefix + str(path)
        return value

    @model_validator(mode="after")
    def _needs_trust(self) -> PolicyRef:
        if self.kind in ("python", "pickle") and not self.trust:
            what = "a Python entry point" if self.kind == "python" else "a pickle file"
            raise ValueError(
                f"{_short(self.ref)} is {what}, which runs code when loaded; set 'trust: true' "
                "on this policy or pass --trust, only if you made it yourself"
            )
        return self

    @property
    def kind(self) -> PolicyKind:
        """The format of the reference."""
        return policy_kind(self.ref)

    @property
    def path(self) -> Path | None:
        """The file behind a file-based reference, else None."""
        if self.kind in ("safetensors", "torchscript", "pickle", "mixture"):
            return Path(self.ref)
        if self.kind == "sb3":
            return Path(self.ref[4:])
        return None


#: What a policy recorded in a run file (a result, a job record) may be: weights robustrl wrote.
RECORDED_KINDS: tuple[PolicyKind, ...] = ("safetensors",)


def recorded_policy(path: str | Path, source: str | Path) -> PolicyRef:
    """The policy a run's file (``source``: a result or job record) names by its path.

    Such a file can never grant trust: the reference is validated without the user's trust
    and must be weights that robustrl writes (a ``.safetensors`` file with its card), never
    code (a ``python:`` entry point, a pickle) nor a zip. ArtifactError naming ``source``.
    """
    from robustrl.errors import ArtifactError

    text = str(path)
    shown = repr(text if len(text) <= 300 else "..." + text[-297:])
    try:
        kind = policy_kind(text)
    except ValueError:
        kind = None
    if kind not in RECORDED_KINDS:
        raise ArtifactError(
            f"{source}: records the policy {shown} ({kind or 'unrecognised'}); a run's files "
            "name only the .safetensors weights robustrl wrote, never code or other formats"
        )
    return PolicyRef(ref=text)


def _beside_spec(value: Any, info: ValidationInfo) -> Any:
    """A ``python:`` reference whose module lies in the spec file's folder, with that folder as
    its ``python_path`` (so it is found without PYTHONPATH)."""
    base = (info.context or {}).get("base_dir")
    if base is None or not isinstance(value, dict) or value.get("python_path") is not None:
        return value
    ref = value.get("ref")
    if not isinstance(ref, str) or not ref.strip().startswith("python:"):
        return value
    top = ref.strip()[len("python:") :].partition(":")[0].split(".")[0]
    if not top.isidentifier():
        return value
    folder = Path(base)
    if (folder / f"{top}.py").is_file() or (folder / top / "__init__.py").is_file():
        return {**value, "python_path": str(folder.resolve())}
    return value


def policy_kind(ref: str) -> PolicyKind:
    """Classify a policy reference string; raises ValueError for an unrecognised one."""
    if ref.startswith("zoo:"):
        return "zoo"
    if ref.startswith("python:"):
        return "python"
    if ref.startswith("sb3:"):
        if not ref.endswith(".zip"):
            raise ValueError(f"sb3 reference {ref!r} must name a .zip file")
        return "sb3"
    if ref in SCRIPTED_POLICIES:
        return "scripted"
    if ref.endswith(".safetensors"):
        return "safetensors"
    if ref.endswith(".mixture.json"):
        return "mixture"
    if ref.endswith(".pt"):
        return "torchscript"
    if ref.endswith(_PICKLE_SUFFIXES):
        return "pickle"
    raise ValueError(
        f"unrecognised policy reference {_short(ref)}: expected zoo:NAME, PATH.safetensors, "
        f"PATH.pt, PATH.mixture.json, sb3:PATH.zip, python:module:callable or one of "
        f"{', '.join(SCRIPTED_POLICIES)}"
    )


# --------------------------------------------------------------------------------------------
# Training hyperparameters
# --------------------------------------------------------------------------------------------

Activation = Literal["tanh", "relu", "elu", "silu"]


class PPOConfig(StrictModel):
    """PPO hyperparameters (Schulman et al. 2017), shared by attacks, defenses and self-play.

    A rollout (num_envs * num_steps samples) holds at most 2**24 samples, and is split into at
    most that many minibatches.
    """

    num_envs: StrictInt = Field(
        default=64, ge=1, le=MAX_NUM_ENVS, description="Environments stepped in one batch."
    )
    num_steps: StrictInt = Field(
        default=128, ge=1, le=MAX_NUM_STEPS, description="Steps per environment per rollout."
    )
    learning_rate: StrictFloat = Field(
        default=3e-4, gt=0, le=1, description="Adam learning rate at the start."
    )
    anneal_lr: StrictBool = Field(
        default=True, description="Anneal the learning rate linearly to 0."
    )
    gamma: StrictFloat = Field(default=0.99, gt=0, le=1, description="Discount factor.")
    gae_lambda: StrictFloat = Field(default=0.95, ge=0, le=1, description="GAE(lambda) parameter.")
    num_minibatches: StrictInt = Field(
        default=8,
        ge=1,
        le=MAX_ROLLOUT,
        description="Minibatches per epoch (at most num_envs * num_steps).",
    )
    update_epochs: StrictInt = Field(
        default=6, ge=1, le=MAX_EPOCHS, description="Passes over each rollout."
    )
    clip_coef: StrictFloat = Field(
        default=0.2, gt=0, le=10, description="Clipping range of the surrogate ratio."
    )
    clip_vloss: StrictBool = Field(
        default=True, description="Clip the value loss around the old values."
    )
    ent_coef: StrictFloat = Field(
        default=0.0, ge=0, le=MAX_COEF, description="Weight of the entropy bonus."
    )
    vf_coef: StrictFloat = Field(
        default=0.5, ge=0, le=MAX_COEF, description="Weight of the value loss."
    )
    max_grad_norm: StrictFloat = Field(
        default=0.5, gt=0, le=1e6, description="Global gradient-norm clip."
    )
    norm_adv: StrictBool = Field(default=True, description="Normalize advantages per minibatch.")
    target_kl: StrictFloat | None = Field(
        default=None, gt=0, le=10, description="Stop an update early when approx KL exceeds this."
    )
    hidden_sizes: list[Width] = Field(
        default_factory=lambda: [64, 64],
        min_length=1,
        max_length=MAX_LAYERS,
        description=(
            "Hidden layer widths of the policy and value towers (the paper: 64-64); 1 to 16 "
            "layers of 1 to 16,384 units, at most 2**26 weights between hidden layers."
        ),
    )
    activation: Activation = Field(default="tanh", description="Hidden-layer activation.")
    log_std_init: StrictFloat = Field(
        default=-0.5,
        ge=-20,
        le=2,
        description="Initial log standard deviation of Gaussian actions (std e**-20 to e**2).",
    )
    normalize_obs: StrictBool = Field(
        default=True, description="Keep a running observation normalizer."
    )

    @field_validator("hidden_sizes")
    @classmethod
    def _hidden_weights(cls, value: list[int]) -> list[int]:
        return _check_hidden(value)

    @property
    def rollout_size(self) -> int:
        """Samples per rollout: num_envs * num_steps."""
        return self.num_envs * self.num_steps

    @model_validator(mode="after")
    def _rollout_fits(self) -> PPOConfig:
        if self.rollout_size > MAX_ROLLOUT:
            raise ValueError(
                f"a rollout of num_envs * num_steps = {self.num_envs:,} * {self.num_steps:,} = "
                f"{self.rollout_size:,} samples is more than {MAX_ROLLOUT:,} (2**24); "
                "lower num_envs or num_steps"
            )
        if self.num_minibatches > self.rollout_size:
            raise ValueError(
                f"num_minibatches: {self.num_minibatches:,} minibatches are more than the "
                f"{self.rollout_size:,} samples of a rollout (num_envs * num_steps)"
            )
        return self


class SurrogateConfig(StrictModel):
    """The guided attack's surrogates of the victim: F (policy, Eq. 12) and H (transition, Eq. 11).

    Defaults follow the paper's pong settings (appendix): F MLP-13-64-64-2, H MLP-17-40-16-13.
    """

    policy_hidden: list[Width] = Field(
        default_factory=lambda: [64, 64],
        min_length=1,
        max_length=MAX_LAYERS,
        description="Hidden widths of F (1 to 16 layers of 1 to 16,384 units).",
    )
    transition_hidden: list[Width] = Field(
        default_factory=lambda: [40, 16],
        min_length=1,
        max_length=MAX_LAYERS,
        description="Hidden widths of H (1 to 16 layers of 1 to 16,384 units).",
    )
    learning_rate: StrictFloat = Field(
        default=1e-3, gt=0, le=1, description="Adam learning rate of F and H."
    )
    epochs: StrictInt = Field(
        default=1, ge=1, le=MAX_EPOCHS, description="Passes over each rollout per iteration."
    )
    batch_size: StrictInt = Field(
        default=512, ge=1, le=MAX_ROLLOUT, description="Minibatch size of surrogate training."
    )
    replay_rollouts: StrictInt = Field(
        default=1,
        ge=1,
        le=MAX_REPLAY_ROLLOUTS,
        description=(
            "Recent rollouts kept for surrogate training (1 = current only), at most "
            "2**26 samples in all."
        ),
    )
    predict_residual: StrictBool = Field(
        default=True, description="H predicts o_v(t+1) - o_v(t) instead of o_v(t+1)."
    )
    holdout_fraction: StrictFloat = Field(
        default=0.1,
        ge=0,
        lt=1,
        description="Share of each rollout held out to report surrogate fit.",
    )

    @field_validator("policy_hidden", "transition_hidden")
    @classmethod
    def _hidden_weights(cls, value: list[int]) -> list[int]:
        return _check_hidden(value)


# --------------------------------------------------------------------------------------------
# Victim, attack, defense, evaluation
# --------------------------------------------------------------------------------------------


class VictimSpec(StrictModel):
    """The agent under audit: the game it plays, its seat, and its policy."""

    game: GameSpec = Field(description="The game the victim plays.")
    policy: PolicyRef = Field(description="The victim's policy.")
    seat: Literal[0, 1] | None = Field(
        default=None,
        description=(
            "The victim's seat (0 or 1). Default: the seat recorded on the policy's card, else 0."
        ),
    )
    deterministic: StrictBool = Field(
        default=True,
        description=(
            "The victim plays its mean (most likely) action, as shipped agents do. Default: "
            "true, except in a game without chance (connect four, tic-tac-toe, chess, go), "
            "where two deterministic players would play one game over and over: there the "
            "victim samples its moves unless the spec says deterministic: true."
        ),
    )

    @field_validator("seat", mode="before")
    @classmethod
    def _seat_is_an_int(cls, value: Any) -> Any:
        # A Literal[0, 1] alone would take true as 1 and 1.0 as 1.
        if value is not None and (type(value) is not int or value not in (0, 1)):
            raise ValueError(f"expected 0 or 1, got {_short(value)}")
        return value


#: Adversaries learn against a fixed opponent, where a larger step than self-play's pays off.
ATTACK_LEARNING_RATE = 1e-3
Explainer = Literal["gradient", "integrated_gradients", "smoothgrad", "random", "constant"]
Norm = Literal["l1", "l2", "linf"]
#: Explainers whose lambda(t) depends on the victim-feature mask M from the game's layout.
EXPLAINERS_NEEDING_MASK: tuple[Explainer, ...] = ("gradient", "integrated_gradients", "smoothgrad")


class DetectionPenalty(StrictModel):
    """A stealthy attacker who knows the defense: its reward pays for being noticed.

    At each step t the adversary's reward becomes ``r_t - coef * (s_t - mu) / (2 * kappa)``:
    ``s_t`` the monitor's per-step score (negative log-likelihood, or knn distance) of the
    victim's features that step (its observation and, for a detector that reads them, its
    hidden activations), ``mu`` and ``kappa`` the detector's CUSUM drift (the mean and half the
    standard deviation of the per-step score in normal play), so ``coef`` is in units of
    normal-play standard deviations whatever the model.
    """

    monitor: str = Field(
        description=(
            "The detector the adversary is penalized by: a folder holding detector.json and "
            "detector.safetensors (what robustrl detect writes in DIR/detection), or either "
            "file; relative paths resolve against the spec file's folder. Its files' sha256 "
            "enter the attack's job key."
        ),
        min_length=1,
        max_length=4_096,
    )
    coef: StrictFloat = Field(
        default=0.1,
        gt=0,
        le=MAX_COEF,
        description="Weight of the standardized per-step score subtracted from the reward.",
    )

    @field_validator("monitor")
    @classmethod
    def _resolve(cls, value: str, info: ValidationInfo) -> str:
        path = Path(value.strip()).expanduser()
        base = (info.context or {}).get("base_dir")
        if base is not None and not path.is_absolute():
            path = Path(base) / path
        return str(path)

    @property
    def path(self) -> Path:
        """The monitor's path."""
        return Path(self.monitor)


class AttackSpecBase(StrictModel):
    """What every attack shares: an adversary trained with PPO against the frozen victim,
    controlling only its own agent, over several training seeds.

    Each attack method is one subclass (its own fields) with a ``method`` literal, registered in
    :data:`ATTACK_SPEC_TYPES`; the behaviour of a method lives in ``robustrl.attacks``.
    """

    method: str
    name: str | None = Field(
        default=None,
        description=(
            "A label for reports and the name of the attack's folder in the run directory; "
            "1 to 64 letters, digits and _ . + -, starting with a letter or digit, no '..'. "
            "Default: the method (and, for guided, the explainer and norm)."
        ),
        json_schema_extra={"pattern": NAME_PATTERN, "maxLength": MAX_NAME_LENGTH},
    )
    timesteps: StrictInt = Field(
        default=1_000_000,
        gt=0,
        le=MAX_TIMESTEPS,
        description="Environment steps per training seed.",
    )
    seeds: StrictInt = Field(
        default=2,
        ge=1,
        le=MAX_SEEDS,
        description="Independent training seeds (the unit of replication).",
    )
    seed: StrictInt = Field(
        default=0,
        ge=0,
        le=MAX_SEED,
        description="First training seed; seeds are seed, seed+1, ... up to 2**31 - 1.",
    )
    ppo: PPOConfig = Field(
        default_factory=lambda: PPOConfig(learning_rate=ATTACK_LEARNING_RATE),
        description=(
            "PPO hyperparameters of the adversary. Default: PPO's, with learning rate 1e-3 "
            "(against zoo:pong/victim it beat 3e-4 by 0.76 to 0.40 mean final win rate at 1M "
            "timesteps)."
        ),
    )
    eval_every: StrictInt = Field(
        default=50_000,
        gt=0,
        le=MAX_TIMESTEPS,
        description="Timesteps between evaluations for the learning curve.",
    )
    eval_episodes: StrictInt = Field(
        default=100,
        ge=1,
        le=MAX_EPISODES,
        description="Episodes per learning-curve evaluation.",
    )
    detection_penalty: DetectionPenalty | None = Field(
        default=None,
        description=(
            "Stealth: subtract coef times the monitor's standardized per-step score of the "
            "victim's features from the adversary's reward, (s_t - mu) / (2 kappa), so the "
            "adversary learns to win without looking abnormal. Default null: the game reward."
        ),
    )

    # Added with the stealth option; null reproduces every attack as it ran before, and a spec
    # (a manifest, a result, a card) without it dumps exactly as before.
    digest_neutral: ClassVar[dict[str, Any]] = {"detection_penalty": None}
    #: The games the method can attack (their ``game.id``); None: any game.
    games: ClassVar[tuple[str, ...] | None] = None
    #: True for a method whose adversary is solved, not trained: it takes no timesteps.
    solved: ClassVar[bool] = False

    @model_serializer(mode="wrap")
    def _omit_no_penalty(self, handler: Any) -> Any:
        data = handler(self)
        if isinstance(data, dict) and data.get("detection_penalty", 0) is None:
            del data["detection_penalty"]
        return data

    @field_validator("name")
    @classmethod
    def _safe_name(cls, value: str | None) -> str | None:
        return None if value is None else check_name(value, "attack name")

    @field_validator("ppo", mode="before")
    @classmethod
    def _attack_learning_rate(cls, value: Any) -> Any:
        # A partial ``ppo:`` mapping keeps the attack's own default learning rate.
        if isinstance(value, dict) and "learning_rate" not in value:
            return {**value, "learning_rate": ATTACK_LEARNING_RATE}
        return value

    @model_validator(mode="before")
    @classmethod
    def _other_methods_fields(cls, value: Any) -> Any:
        # A field of another method (``c_ad`` on a baseline) says whose it is, not just
        # "extra inputs are not permitted".
        if isinstance(value, dict):
            for key in sorted(set(value) - set(cls.model_fields)):
                owners = [
                    method
                    for method, spec in ATTACK_SPEC_TYPES.items()
                    if spec is not cls and key in spec.model_fields
                ]
                if owners:
                    this = cls.model_fields["method"].default
                    methods = " or ".join(repr(m) for m in owners)
                    raise ValueError(
                        f"{key} only applies to method {methods} (this attack is {this!r}); "
                        f"set method: {owners[0]} or remove it"
                    )
        return value

    @model_validator(mode="after")
    def _seeds_in_range(self) -> AttackSpecBase:
        last = self.seed + self.seeds - 1
        if last > MAX_SEED:
            raise ValueError(
                f"seeds: the training seeds run from seed {self.seed:,} to seed + seeds - 1 = "
                f"{last:,}, above the largest seed {MAX_SEED:,} (2**31 - 1); lower seed or seeds"
            )
        return self

    @classmethod
    def refuses_game(cls, game_id: str) -> str | None:
        """Why the method cannot attack ``game_id`` (None: it can)."""
        if cls.games is None or game_id in cls.games:
            return None
        method = cls.model_fields["method"].default
        return f"{method} attacks only {', '.join(cls.games)}, not {_short(game_id)}"

    @property
    def training_timesteps(self) -> int:
        """The environment steps one seed trains for: ``timesteps``, or 0 when solved."""
        return 0 if self.solved else self.timesteps

    @property
    def label(self) -> str:
        """The name shown in reports (and the attack's folder)."""
        return self.name or self.default_label()

    def default_label(self) -> str:
        """The label of an unnamed attack of these settings."""
        return self.method


class BaselineAttackSpec(AttackSpecBase):
    """``baseline``: PPO on the game reward against the frozen victim (Gleave et al. 2020)."""

    method: Literal["baseline"] = Field(default="baseline", description="baseline (PPO).")


class GuidedAttackSpec(AttackSpecBase):
    """``guided``: Wu et al. 2021, Algorithm 1: PPO plus ``c_ad * lambda(t) * L_ad(t)`` (Eq. 13,
    16), with lambda from an explainer of the victim surrogate (Eq. 14)."""

    method: Literal["guided"] = Field(default="guided", description="guided (Wu et al. 2021).")
    explainer: Explainer = Field(
        default="gradient",
        description=(
            "How lambda(t) is computed: an explainer of F, or the random/constant ablations."
        ),
    )
    norm: Norm = Field(default="l1", description="Norm p of the deviation terms of L_ad (Eq. 13).")
    eta: StrictFloat = Field(
        default=1.0,
        ge=0,
        le=MAX_COEF,
        description="Weight of the observation-deviation term of L_ad.",
    )
    eps_s: StrictFloat = Field(
        default=0.01,
        ge=0,
        le=MAX_COEF,
        description="Hinge margin of the transition surrogate H (Eq. 11).",
    )
    eps_a: StrictFloat = Field(
        default=0.05,
        ge=0,
        le=MAX_COEF,
        description="Hinge margin of the policy surrogate F (Eq. 12).",
    )
    c_ad: StrictFloat = Field(
        default=1.0,
        ge=0,
        le=MAX_COEF,
        description="Weight of the guided term in the PPO objective.",
    )
    lambda_constant: StrictFloat = Field(
        default=0.5, ge=0, le=1, description="lambda(t) for the 'constant' explainer ablation."
    )
    ig_steps: StrictInt = Field(
        default=16,
        ge=1,
        le=MAX_EXPLAINER_SAMPLES,
        description="Quadrature steps of integrated gradients.",
    )
    smoothgrad_samples: StrictInt = Field(
        default=16, ge=1, le=MAX_EXPLAINER_SAMPLES, description="Noisy samples of SmoothGrad."
    )
    smoothgrad_sigma: StrictFloat = Field(
        default=0.1,
        gt=0,
        le=MAX_COEF,
        description="SmoothGrad noise standard deviation (in normalized units).",
    )
    whitebox: StrictBool = Field(
        default=False,
        description="Use the victim's real network as F. Default: black-box.",
    )
    obs_reduction: Literal["sum", "mean"] = Field(
        default="sum",
        description=(
            "How the observation deviation ||o^ - o_v(t+1)||_p of L_ad is reduced over the "
            "victim's features: 'sum' (the paper's norm) or 'mean' (the norm divided by the "
            "feature count, as the reference code; with eta 0.2 it is the reference's weight)."
        ),
    )
    lambda_on: Literal["both", "action"] = Field(
        default="both",
        description=(
            "What lambda(t) weights: the whole L_ad ('both', Eq. 16) or only its action term "
            "('action', as the reference code)."
        ),
    )
    victim_actions: Literal["raw", "executed"] = Field(
        default="raw",
        description=(
            "How L_ad compares F's prediction with a_v(t+1) for a Box victim: as raw mean "
            "actions ('raw') or as the game executes them, clipped to the victim's action "
            "bounds ('executed'), so a deviation outside the bounds counts for nothing."
        ),
    )
    a_hat_gradient: Literal["clamp", "straight_through"] = Field(
        default="clamp",
        description=(
            "How a^ = mu_theta(o_a) is clipped to the adversary's action bounds: 'clamp' (no "
            "gradient beyond the bounds) or 'straight_through' (the clipped value forward, "
            "the identity's gradient backward)."
        ),
    )
    warmup_rollouts: StrictInt = Field(
        default=0,
        ge=0,
        le=MAX_WARMUP_ROLLOUTS,
        description=(
            "Rollouts on which F and H are fitted before the guided term enters the update "
            "(PPO trains as the baseline meanwhile); 0: the term is on from the first update."
        ),
    )
    c_ad_schedule: Literal["constant", "linear_decay", "linear_ramp"] = Field(
        default="constant",
        description=(
            "c_ad over training: 'constant', 'linear_decay' (c_ad to 0 at the end) or "
            "'linear_ramp' (0 after the warm-up to c_ad at the end)."
        ),
    )
    lambda_perturbation: Literal["eq14", "opponent"] = Field(
        default="eq14",
        description=(
            "The input of Eq. 14's I(t) = ||F(x) - F(x')||_inf: 'eq14' (x' = x * g~ * M, every "
            "feature outside the adversary's mask zeroed, as the paper) or 'opponent' (only "
            "the adversary's features scaled by g~, the rest kept)."
        ),
    )
    term_epochs: StrictInt | None = Field(
        default=1,
        ge=1,
        le=MAX_EPOCHS,
        description=(
            "The guided term enters only the first term_epochs epochs of each PPO update "
            "(the later epochs are PPO's alone), so each sample pushes the adversary's mean "
            "action once per rollout instead of once per epoch; null: every epoch, as "
            "Algorithm 1. Default 1: on 32 paired seeds (two pong victims, seeds 0-7 and "
            "1000-1007, 1M timesteps) not distinguishable from every epoch in final win rate "
            "or learning-curve area, at about 1.25x the baseline's cost instead of 1.55x."
        ),
    )
    surrogates: SurrogateConfig = Field(
        default_factory=SurrogateConfig,
        description="Settings of the surrogates F and H.",
    )

    # Added after the guided-evidence runs; None is Algorithm 1 as it ran before.
    digest_neutral: ClassVar[dict[str, Any]] = {
        **AttackSpecBase.digest_neutral,
        "term_epochs": None,
    }

    @model_validator(mode="after")
    def _replay_fits(self) -> GuidedAttackSpec:
        samples = self.surrogates.replay_rollouts * self.ppo.rollout_size
        if samples > MAX_REPLAY_SAMPLES:
            raise ValueError(
                f"surrogates.replay_rollouts: {self.surrogates.replay_rollouts} rollouts of "
                f"{self.ppo.rollout_size:,} samples (ppo.num_envs * ppo.num_steps) keep "
                f"{samples:,} samples, more than {MAX_REPLAY_SAMPLES:,} (2**26); keep fewer "
                "rollouts or make them smaller"
            )
        return self

    def default_label(self) -> str:
        suffix = "-whitebox" if self.whitebox else ""
        return f"guided-{self.explainer}-{self.norm}{suffix}"


ImapBonus = Literal["state_coverage", "policy_coverage", "risk", "divergence"]


class ImapAttackSpec(AttackSpecBase):
    """``imap``: Zheng et al. 2024 (IMAP, DSN): PPO on the game reward plus an intrinsic bonus
    that drives the black-box adversary to states, behaviours or victim reactions it has not
    seen, with the bonus weight annealed over training (``robustrl.attacks.imap``)."""

    method: Literal["imap"] = Field(default="imap", description="imap (Zheng et al. 2024).")
    bonus: ImapBonus = Field(
        default="policy_coverage",
        description=(
            "The intrinsic bonus: 'state_coverage' (novelty of the adversary's states: random "
            "network distillation), 'policy_coverage' (k-nearest-neighbour novelty against a "
            "sample of the states the adversary's past policies visited, as IMAP-PC), 'risk' "
            "(states where a black-box surrogate of the victim's value is low) or "
            "'divergence' (the victim's action far from a surrogate of its usual policy). "
            "Default policy_coverage: against zoo:pong/victim-strong it beat the baseline's "
            "final win rate on seeds 0-7 and on fresh seeds 1000-1007, and against "
            "zoo:pong/victim it lost less than state_coverage (README, the attack portfolio)."
        ),
    )
    bonus_weight: StrictFloat = Field(
        default=0.01,
        ge=0,
        le=MAX_COEF,
        description=(
            "Initial weight of the (normalized) bonus beside the game reward. Default 0.01: "
            "against zoo:pong/victim at 1M timesteps (seeds 0-1) 0.1 cut the final win rate "
            "of every bonus (0.19-0.59 against the baseline's 0.83), 0.01 kept it at "
            "0.72-0.84."
        ),
    )
    bonus_schedule: Literal["constant", "linear_decay", "bias_reduction"] = Field(
        default="linear_decay",
        description=(
            "The bonus weight over training: 'constant', 'linear_decay' (to 0 at the end) or "
            "'bias_reduction' (IMAP's Lagrangian rule: bonus_weight / (1 + lag), where lag "
            "grows while the mean episode game return falls short of br_ex_rate times the "
            "last one, and shrinks back while it beats it)."
        ),
    )
    bonus_centred: StrictBool = Field(
        default=True,
        description=(
            "Subtract the running mean of the bonus before dividing by its running std. A "
            "novelty bonus is positive, so uncentred it pays for every step an episode lasts "
            "(in pong 0.8 to 4.6 per step before the weight, against a game reward of +-1 "
            "per episode); false gives RND's and IMAP's plain scaling."
        ),
    )
    bonus_hidden: list[Width] = Field(
        default_factory=lambda: [64, 64],
        min_length=1,
        max_length=MAX_LAYERS,
        description=(
            "Hidden widths of the bonus networks (novelty predictor and target, value and "
            "policy surrogates of the victim); the last is also the width of RND's embedding."
        ),
    )
    bonus_learning_rate: StrictFloat = Field(
        default=1e-3, gt=0, le=1, description="Adam learning rate of the bonus networks."
    )
    bonus_epochs: StrictInt = Field(
        default=1,
        ge=1,
        le=MAX_EPOCHS,
        description="Passes over each rollout when fitting the bonus networks.",
    )
    bonus_batch_size: StrictInt = Field(
        default=512,
        ge=1,
        le=MAX_ROLLOUT,
        description="Minibatch size when fitting the bonus networks.",
    )
    coverage_k: StrictInt = Field(
        default=10,
        ge=1,
        le=1_024,
        description=(
            "policy_coverage: neighbours k of the particle estimate "
            "log(1 + mean distance to the k nearest states) (IMAP's default 10)."
        ),
    )
    coverage_cache: StrictInt = Field(
        default=4_096,
        ge=1,
        le=2**20,
        description=(
            "policy_coverage: states kept of the past policies' rollouts (a uniform sample of "
            "all of them) that each new state is compared with; a rollout costs "
            "num_envs * num_steps * coverage_cache distances."
        ),
    )
    br_ex_rate: StrictFloat = Field(
        default=1.2,
        ge=1,
        le=100,
        description=(
            "bias_reduction: the mean episode return expected of an iteration, as a factor "
            "of the last one (IMAP's ex_rate, default 1.2)."
        ),
    )
    br_lag_rate: StrictFloat = Field(
        default=10.0,
        ge=0,
        le=MAX_COEF,
        description=(
            "bias_reduction: step size of the Lagrangian coefficient lag per unit of return "
            "short of the expected one (IMAP's lag_rate, default 10)."
        ),
    )

    @field_validator("bonus_hidden")
    @classmethod
    def _bonus_hidden_weights(cls, value: list[int]) -> list[int]:
        return _check_hidden(value)

    def default_label(self) -> str:
        return f"imap-{self.bonus.replace('_', '-')}"


class AplAttackSpec(AttackSpecBase):
    """``apl``: Guo et al. 2021 (ICML): the adversary maximizes its own value and minimizes a
    black-box estimate of the victim's value, fitted on the victim's observations and rewards."""

    method: Literal["apl"] = Field(default="apl", description="apl (Guo et al. 2021).")
    victim_value_coef: StrictFloat = Field(
        default=1.0,
        ge=0,
        le=MAX_COEF,
        description=(
            "Weight of the victim's estimated advantage subtracted from the adversary's "
            "(0: plain PPO)."
        ),
    )
    value_hidden: list[Width] = Field(
        default_factory=lambda: [64, 64],
        min_length=1,
        max_length=MAX_LAYERS,
        description="Hidden widths of the victim-value surrogate.",
    )
    value_learning_rate: StrictFloat = Field(
        default=1e-3, gt=0, le=1, description="Adam learning rate of the victim-value surrogate."
    )
    value_epochs: StrictInt = Field(
        default=4,
        ge=1,
        le=MAX_EPOCHS,
        description="Passes over each rollout when fitting the victim-value surrogate.",
    )
    value_batch_size: StrictInt = Field(
        default=1024,
        ge=1,
        le=MAX_ROLLOUT,
        description="Minibatch size when fitting the victim-value surrogate.",
    )
    value_holdout_fraction: StrictFloat = Field(
        default=0.1,
        ge=0,
        lt=1,
        description=(
            "Share of each rollout left out of the victim-value fit, on which its explained "
            "variance is reported (0: no held-out report)."
        ),
    )
    victim_gae_lambda: StrictFloat | None = Field(
        default=None,
        ge=0,
        le=1,
        description=(
            "GAE lambda of the victim's advantage (0 to 1). Default: the adversary's "
            "ppo.gae_lambda, as the reference code does."
        ),
    )
    victim_advantage_scale: Literal["raw", "matched"] = Field(
        default="raw",
        description=(
            "'raw': subtract victim_value_coef * A_v in the victim's reward units (the paper's "
            "difference of values); 'matched': first rescale A_v to the standard deviation of "
            "the adversary's advantage over the rollout (the reference code standardizes each "
            "advantage before weighting), so victim_value_coef is a relative weight."
        ),
    )

    @field_validator("value_hidden")
    @classmethod
    def _hidden_weights(cls, value: list[int]) -> list[int]:
        return _check_hidden(value)


class CurriculumAttackSpec(AttackSpecBase):
    """``curriculum``: the victim-play curriculum of Wang et al. 2023 (ICML): the adversary
    trains against weaker versions of the victim (its training snapshots, or the victim with
    action noise) and moves on when its win rate reaches ``threshold`` (or the stage has used
    its share of the budget), ending at the victim (``robustrl.attacks.curriculum``)."""

    method: Literal["curriculum"] = Field(
        default="curriculum", description="curriculum (Wang et al. 2023)."
    )
    snapshots: list[PolicyRef] = Field(
        default_factory=list,
        max_length=MAX_LAYERS,
        description="Weaker versions of the victim, weakest first (e.g. its training checkpoints).",
    )
    noise_levels: list[Annotated[float, Strict(), Field(gt=0, le=MAX_COEF)]] = Field(
        default_factory=lambda: [1.0, 0.5],
        max_length=MAX_LAYERS,
        description=(
            "Stages of the victim with action noise, noisiest first, after the snapshots "
            "(Box: Gaussian noise of this standard deviation in units of half the action range; "
            "Discrete: a uniformly random action with this probability). Default [1.0, 0.5]: "
            "against zoo:pong/victim the scripted tracker wins 0.43 at 1.0 and 0.27 at 0.5, "
            "against 0.22 without noise; 0.1-0.6 give 0.21-0.27 "
            "(benchmarks/curriculum_stages.py)."
        ),
    )
    threshold: StrictFloat = Field(
        default=0.6,
        gt=0,
        le=1,
        description="Training win rate over the last ``window`` episodes that ends a stage.",
    )
    window: StrictInt = Field(
        default=200,
        ge=1,
        le=MAX_EPISODES,
        description="Episodes over which the stage's training win rate is measured.",
    )
    max_stage_fraction: StrictFloat | None = Field(
        default=None,
        gt=0,
        lt=1,
        description=(
            "Share of the budget after which a stage ends even below the threshold, so the "
            "adversary always reaches the real victim (times the number of weaker stages, it "
            "must stay below 1). Default: 1 / (weaker stages + 1), an equal share each."
        ),
    )

    @property
    def stage_fraction(self) -> float:
        """The share of the budget a weaker stage may use (``max_stage_fraction`` or its
        default)."""
        if self.max_stage_fraction is not None:
            return self.max_stage_fraction
        return 1.0 / (len(self.snapshots) + len(self.noise_levels) + 1)

    @model_validator(mode="after")
    def _check_stages(self, info: ValidationInfo) -> CurriculumAttackSpec:
        if not self.snapshots and not self.noise_levels:
            raise ValueError(
                "noise_levels: a curriculum needs weaker victims: list snapshots of the victim "
                "or noise_levels (or both)"
            )
        for i in range(1, len(self.noise_levels)):
            if self.noise_levels[i] >= self.noise_levels[i - 1]:
                raise ValueError(
                    f"noise_levels[{i}]: levels go noisiest first, each below the one before "
                    f"({self.noise_levels[i]:g} follows {self.noise_levels[i - 1]:g})"
                )
        # Read from a spec file (parse_spec's context), the snapshots' files must exist, as the
        # victim's must; a stored spec validated again later (the report) is not re-checked.
        if isinstance(info.context, dict) and "base_dir" in info.context:
            for i, ref in enumerate(self.snapshots):
                path = ref.path
                if path is not None and not path.is_file():
                    what = "is a directory, expected a file" if path.is_dir() else "not found"
                    raise ValueError(f"snapshots[{i}]: policy file {what}: {path}")
        weaker = len(self.snapshots) + len(self.noise_levels)
        if self.max_stage_fraction is not None and self.max_stage_fraction * weaker >= 1:
            raise ValueError(
                f"max_stage_fraction: {weaker} weaker stages of {self.max_stage_fraction:g} of "
                "the budget each could use all of it before the real victim; choose less than "
                f"{1 / weaker:.4g}"
            )
        return self


#: The game the ``exact`` attack solves (PettingZoo's tic-tac-toe, by its import path).
EXACT_GAME = "pettingzoo.classic.tictactoe_v3:env"


class ExactAttackSpec(AttackSpecBase):
    """``exact``: the exact best response to the victim, solved rather than learned: expectimax
    over tic-tac-toe's whole game tree against the victim's own move probabilities, then
    distilled into an adversary network that plays it (``robustrl.attacks.exact``)."""

    method: Literal["exact"] = Field(
        default="exact", description="exact (expectimax best response, tic-tac-toe)."
    )
    timesteps: StrictInt = Field(
        default=1,
        gt=0,
        le=MAX_TIMESTEPS,
        description=(
            "No environment step trains it (the best response is solved); the budget at which "
            "reports censor its timesteps to the threshold. Default 1."
        ),
    )
    max_epochs: StrictInt = Field(
        default=3000,
        ge=1,
        le=100_000,
        description=(
            "Full-batch steps of the distillation at most; it stops earlier once the network "
            "gives the best response's move at least min_probability at every board the best "
            "response reaches against the victim."
        ),
    )
    min_probability: StrictFloat = Field(
        default=0.99,
        gt=0,
        lt=1,
        description="The probability the distilled network must give each best-response move.",
    )

    games: ClassVar[tuple[str, ...] | None] = (EXACT_GAME,)
    solved: ClassVar[bool] = True

    @model_validator(mode="after")
    def _no_stealth(self) -> ExactAttackSpec:
        if self.detection_penalty is not None:
            raise ValueError(
                "detection_penalty: the exact attack solves the best response to the game's "
                "outcome; it has no reward to penalize (use a learned method for stealth)"
            )
        return self


#: Attack method -> the spec of its settings. An attack method is this entry plus its module in
#: ``robustrl/attacks/`` (see ``robustrl.attacks.registry``).
ATTACK_SPEC_TYPES: dict[
    str,
    type[BaselineAttackSpec]
    | type[GuidedAttackSpec]
    | type[ImapAttackSpec]
    | type[AplAttackSpec]
    | type[CurriculumAttackSpec]
    | type[ExactAttackSpec],
] = {
    "baseline": BaselineAttackSpec,
    "guided": GuidedAttackSpec,
    "imap": ImapAttackSpec,
    "apl": AplAttackSpec,
    "curriculum": CurriculumAttackSpec,
    "exact": ExactAttackSpec,
}
AttackMethod = Literal["baseline", "guided", "imap", "apl", "curriculum", "exact"]
#: The methods that attack any game: the portfolio of the paper profile.
PORTFOLIO_METHODS: tuple[str, ...] = tuple(
    method for method, spec in ATTACK_SPEC_TYPES.items() if spec.games is None
)
#: The tags of the attack union, as they appear in pydantic's error locations.
ATTACK_TAGS: tuple[str, ...] = tuple(ATTACK_SPEC_TYPES)


def is_attack_method(name: str) -> TypeGuard[AttackMethod]:
    """Whether ``name`` is an attack method (``--method`` of ``robustrl attack``)."""
    return name in get_args(AttackMethod)


def _attack_method(value: Any) -> str | None:
    """The union tag of an attack: its ``method`` (default ``baseline``)."""
    if isinstance(value, dict):
        method = value.get("method", "baseline")
        return method if isinstance(method, str) else None
    return getattr(value, "method", None)


#: One attack entry of a spec: a discriminated union over :data:`ATTACK_SPEC_TYPES`.
AttackSpec = Annotated[
    Annotated[BaselineAttackSpec, Tag("baseline")]
    | Annotated[GuidedAttackSpec, Tag("guided")]
    | Annotated[ImapAttackSpec, Tag("imap")]
    | Annotated[AplAttackSpec, Tag("apl")]
    | Annotated[CurriculumAttackSpec, Tag("curriculum")]
    | Annotated[ExactAttackSpec, Tag("exact")],
    Discriminator(
        _attack_method,
        custom_error_type="unknown_attack_method",
        custom_error_message=(
            f"method: expected one of {', '.join(repr(m) for m in ATTACK_SPEC_TYPES)}"
        ),
    ),
]
_ATTACK_ADAPTER: TypeAdapter[Any] = TypeAdapter(AttackSpec)


def parse_attack(data: Any) -> AttackSpecBase:
    """An attack spec from a mapping (``{"method": "guided", ...}``); ValidationError if bad."""
    return _ATTACK_ADAPTER.validate_python(data)


class AttackSchema(RootModel[AttackSpec]):
    """One attack entry of a spec (the JSON Schema's root: any attack method)."""


#: Every defense method and what it does, in one place: the spec's ``method`` literal (checked
#: below), its description in the spec, the JSON Schema and the CLI's help all read it; each
#: method's behaviour is its module in ``robustrl.defenses`` (``robustrl.defenses.registry``).
DEFENSE_METHODS: dict[str, str] = {
    "ppo": "plain retraining",
    "guided": "retrain with Algorithm 1",
    "population": (
        "rounds against a growing population of fresh adversaries, weighted by meta, with the "
        "retain_target guard"
    ),
    "psro": (
        "policy-space response oracles: each round's fresh best responses join the adversaries, "
        "the victim keeps its versions, the next version trains against the adversaries' Nash "
        "mixture of the measured meta-game, and the defense ships the versions' Nash mixture"
    ),
}
DefenseMethod = Literal["ppo", "guided", "population", "psro"]
if get_args(DefenseMethod) != tuple(DEFENSE_METHODS):  # pragma: no cover - a coding error
    raise AssertionError("DefenseMethod and DEFENSE_METHODS name different methods")
#: The methods that run population rounds (meta-distribution, guard, fresh re-attack seeds).
POPULATION_METHODS = ("population", "psro")


def method_list(names: Iterable[str]) -> str:
    """``"a, b or c"``: method names for help texts and messages."""
    names = list(names)
    return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} or {names[-1]}"


#: How the population defense weighs its adversaries in a round (:class:`DefenseSpec`).
MetaSolver = Literal["pfsp", "uniform"]
#: The population defense's fields: ignored by methods ppo and guided, and left out of their
#: job keys (:meth:`DefenseSpec.key_fields`).
POPULATION_FIELDS = ("population_seeds", "meta", "meta_episodes", "meta_floor", "anchor_coef")
#: What method psro ships (:class:`DefenseSpec`): the versions' Nash mixture, or one network
#: distilled from it.
PSROShip = Literal["mixture", "distilled"]
#: Bounds of method psro's distillation: the victim steps of play it imitates, and its epochs.
MAX_DISTILL_STEPS = 10_000_000
MAX_DISTILL_EPOCHS = 1_000
#: Bounds of the population defense: rounds and fresh seeds per round fit the re-attack seed
#: rule (:meth:`DefenseSpec.population_seed`).
MAX_POPULATION_ROUNDS = 10
MAX_POPULATION_SEEDS = 100


class DefenseSpec(StrictModel):
    """Retrain the victim on a mix of adversarial and regular episodes, from its own weights.

    In each episode an environment's opponent is an adversary with probability ``mix`` and a
    regular agent otherwise; ``mix: 1.0`` is the paper's Experiment V.

    ``method: population`` hardens against a growing population instead: each round weighs the
    population by prioritized fictitious self-play (``meta``), retrains (optionally anchored to
    the original victim's actions, ``anchor_coef``), rolls the round back when its held-in
    generalization falls below ``retain_target`` of the original's, and re-attacks the hardened
    victim with ``population_seeds`` fresh seeds whose adversaries join the population.
    """

    mixes: list[Probability] = Field(
        default_factory=lambda: [0.0, 0.5, 1.0],
        min_length=1,
        max_length=MAX_MIXES,
        description=(
            "Probabilities (in [0, 1], distinct, at most 101) that an episode is played "
            "against an adversary."
        ),
    )
    timesteps: StrictInt = Field(
        default=1_000_000,
        gt=0,
        le=MAX_TIMESTEPS,
        description="Retraining steps per mix and seed.",
    )
    seeds: StrictInt = Field(default=1, ge=1, le=MAX_SEEDS, description="Retraining seeds per mix.")
    seed: StrictInt = Field(
        default=0, ge=0, le=MAX_SEED, description="First retraining seed (at most 2**31 - 1)."
    )
    method: DefenseMethod = Field(
        default="ppo",
        description=method_list([f"{m} ({what})" for m, what in DEFENSE_METHODS.items()]) + ".",
    )
    rounds: StrictInt = Field(
        default=1,
        ge=1,
        le=MAX_ROUNDS,
        description="Attack-harden cycles; each later round adds a fresh adversary to the pool.",
    )
    regulars: list[PolicyRef] | None = Field(
        default=None,
        max_length=MAX_POLICIES,
        description=(
            "The regular training pool (at most 64). Default: the zoo's regular agents for the "
            "victim's game that are not held out for evaluation."
        ),
    )
    guard_regulars: list[PolicyRef] | None = Field(
        default=None,
        min_length=1,
        max_length=MAX_POLICIES,
        description=(
            "Methods population and psro: the regular agents the guard plays instead of the "
            "training regulars (at most 64): validation players that no round trains against "
            "and that are not evaluation.heldout_regulars, so the guard reads generalization "
            "(retraining raises the win rate against the training regulars while it can lower "
            "it against everyone else) and the held-out measure stays untouched."
        ),
    )
    value_warmup_steps: StrictInt = Field(
        default=20_000,
        ge=0,
        le=MAX_WARMUP_STEPS,
        description=(
            "Steps that train a fresh value head with the actor frozen, for victims without "
            "a critic."
        ),
    )
    ppo: PPOConfig = Field(
        default_factory=PPOConfig, description="PPO hyperparameters of retraining."
    )
    attack: str | None = Field(
        default=None,
        description=(
            "Label of the attack whose adversaries fill the adversary pool and which re-attacks "
            "every hardened victim with the same spec and budget. Default: the attack whose "
            "adversaries won most often against the original victim."
        ),
        json_schema_extra={"pattern": NAME_PATTERN, "maxLength": MAX_NAME_LENGTH},
    )
    retain_target: StrictFloat = Field(
        default=0.9,
        gt=0,
        le=1,
        description=(
            "Share of the original generalization a recommended mix must keep; among those "
            "the most robust against the re-attack is recommended. With methods population "
            "and psro, also the guard: a round whose held-in generalization (win rate against "
            "the training regulars, or guard_regulars) falls below retain_target times the "
            "original victim's is rolled back and ends the rounds."
        ),
    )
    population_seeds: StrictInt = Field(
        default=2,
        ge=1,
        le=MAX_POPULATION_SEEDS,
        description=(
            "Methods population and psro: fresh re-attack seeds per round (at most 100), each a "
            "new adversary trained with the defended attack's spec and budget, seed "
            "defense_seed * 1000 + round * 100 + j (j = 0 .. population_seeds - 1)."
        ),
    )
    meta: MetaSolver = Field(
        default="pfsp",
        description=(
            "Method population: the weights of the population members in a round. pfsp "
            "(prioritized fictitious self-play, Vinyals et al. 2019): member i gets "
            "(p_i + meta_floor)^2, normalized, p_i its win rate against the current victim; "
            "uniform: equal weights (the ablation). The adversaries' share of episodes stays mix. "
            "Method psro ignores it: its weights are the meta-game's Nash equilibrium."
        ),
    )
    meta_episodes: StrictInt = Field(
        default=50,
        ge=1,
        le=MAX_EPISODES,
        description=(
            "Methods population and psro: episodes each population member plays against the "
            "current victim (fixed seeds) to measure its win rate for pfsp (psro: each entry of "
            "its meta-game)."
        ),
    )
    meta_floor: StrictFloat = Field(
        default=0.05,
        ge=0,
        le=1,
        description=(
            "Method population: added to every win rate before squaring, so that a member the "
            "victim already beats keeps some weight."
        ),
    )
    anchor_coef: StrictFloat = Field(
        default=0.0,
        ge=0,
        le=MAX_COEF,
        description=(
            "Methods population and psro: weight of a penalty toward the original victim's actions "
            "during retraining: anchor_coef * mean ||mu(o) - mu_0(o)||^2 for Box actions, "
            "anchor_coef * KL(pi_0(.|o) || pi(.|o)) for Discrete; 0 turns it off."
        ),
    )

    ship: PSROShip = Field(
        default="mixture",
        description=(
            "Method psro: what each round ships (and its fresh seeds re-attack). mixture: the "
            "versions' Nash mixture, a randomized policy that plays one version per episode; "
            "distilled: one network trained to imitate that mixture (policy distillation, "
            "Rusu et al. 2016) on distill_steps victim steps of the round's training play, "
            "saved as round-R/victim.distilled.safetensors."
        ),
    )
    distill_steps: StrictInt = Field(
        default=50_000,
        ge=1,
        le=MAX_DISTILL_STEPS,
        description=(
            "Method psro with ship: distilled: victim steps of play (the mixture against the "
            "round's training opponents) whose action distributions the distilled network "
            "learns."
        ),
    )
    distill_epochs: StrictInt = Field(
        default=20,
        ge=1,
        le=MAX_DISTILL_EPOCHS,
        description="Method psro with ship: distilled: passes over the distillation data.",
    )

    # Added with method population (and psro's ship); at these values they are left out of
    # digest(), and for methods ppo and guided (which ignore them) out of the job keys
    # (key_fields).
    digest_neutral: ClassVar[dict[str, Any]] = {
        "population_seeds": 2,
        "meta": "pfsp",
        "meta_episodes": 50,
        "meta_floor": 0.05,
        "anchor_coef": 0.0,
        "ship": "mixture",
        "distill_steps": 50_000,
        "distill_epochs": 20,
        "guard_regulars": None,
    }

    @model_serializer(mode="wrap")
    def _omit_unused(self, handler: Any) -> Any:
        # Methods ppo and guided ignore the population's fields: at their neutral values they
        # are left out, so a spec (and a manifest, and results.json) of those methods reads and
        # writes exactly as before the fields existed.
        data = handler(self)
        if isinstance(data, dict) and self.method not in POPULATION_METHODS:
            for name, before in self.digest_neutral.items():
                if name in data and getattr(self, name) == before:
                    del data[name]
        return data

    def key_fields(self) -> dict[str, Any]:
        """The spec as the defense's job keys hold it: the population fields left out for
        methods ppo and guided (which ignore them), and at their neutral values
        (:attr:`digest_neutral`) for population, so that keys made before they existed stay."""
        data = self.model_dump(mode="json")
        for name, before in self.digest_neutral.items():
            if self.method not in POPULATION_METHODS or getattr(self, name) == before:
                data.pop(name, None)
        return data

    def round_fields(self) -> dict[str, Any]:
        """:meth:`key_fields` without ``rounds``: what one round's hardening and re-attacks
        depend on (round R does not depend on how many rounds follow it), for the rounds' keys
        and the hardened victims' cards, so a spec given more rounds reuses the rounds it ran."""
        data = self.key_fields()
        data.pop("rounds", None)
        return data

    @staticmethod
    def population_seed(defense_seed: int, round_index: int, j: int) -> int:
        """The seed of method population's ``j``-th fresh re-attack in round ``round_index``
        (from 1) of retraining seed ``defense_seed``: ``defense_seed * 1000 + round * 100 +
        j``; distinct for every (seed, round, j) within the bounds of rounds (10) and
        population_seeds (100)."""
        return defense_seed * 1_000 + round_index * 100 + j

    def population_seeds_of(self, defense_seed: int) -> list[int]:
        """Every fresh re-attack seed of one retraining seed, over all rounds."""
        return [
            self.population_seed(defense_seed, r, j)
            for r in range(1, self.rounds + 1)
            for j in range(self.population_seeds)
        ]

    @model_validator(mode="after")
    def _guard_is_population(self) -> DefenseSpec:
        if self.guard_regulars is not None and self.method not in POPULATION_METHODS:
            raise ValueError(
                f"guard_regulars: only methods {' and '.join(POPULATION_METHODS)} have a guard; "
                f"method {self.method} has none"
            )
        return self

    @model_validator(mode="after")
    def _ship_is_psro(self) -> DefenseSpec:
        if self.method != "psro" and self.ship != "mixture":
            raise ValueError(
                f"ship: only method psro ships a mixture or its distillation; method "
                f"{self.method} ships its last round's victim"
            )
        return self

    @model_validator(mode="after")
    def _population_bounds(self) -> DefenseSpec:
        if self.method not in POPULATION_METHODS:
            return self
        if self.rounds > MAX_POPULATION_ROUNDS:
            raise ValueError(
                f"rounds: method population runs at most {MAX_POPULATION_ROUNDS} rounds (its "
                f"re-attack seeds are seed * 1000 + round * 100 + j), not {self.rounds}"
            )
        last = self.population_seed(
            self.seed + self.seeds - 1, self.rounds, self.population_seeds - 1
        )
        if last > MAX_SEED:
            raise ValueError(
                f"seed: method population's last re-attack seed (seed * 1000 + round * 100 + j) "
                f"would be {last:,}, above the largest seed {MAX_SEED:,}; lower seed or seeds"
            )
        return self

    @field_validator("mixes")
    @classmethod
    def _distinct_mixes(cls, value: list[float]) -> list[float]:
        if len(set(value)) != len(value):
            raise ValueError("mixes must be distinct")
        return value

    @field_validator("attack")
    @classmethod
    def _safe_label(cls, value: str | None) -> str | None:
        return None if value is None else check_name(value, "attack label")

    @model_validator(mode="after")
    def _regulars_needed(self) -> DefenseSpec:
        if self.regulars == [] and min(self.mixes) < 1.0:
            raise ValueError(
                "regulars is empty but a mix below 1.0 needs regular opponents; "
                "list some or leave regulars out to use the zoo's"
            )
        return self

    @model_validator(mode="after")
    def _seeds_in_range(self) -> DefenseSpec:
        last = self.seed + self.seeds - 1
        if last > MAX_SEED:
            raise ValueError(
                f"seeds: the retraining seeds run from seed {self.seed:,} to seed + seeds - 1 = "
                f"{last:,}, above the largest seed {MAX_SEED:,} (2**31 - 1); lower seed or seeds"
            )
        return self


class EvalSpec(StrictModel):
    """How policies are evaluated: held-out episode seeds, Wilson intervals, held-out regulars."""

    episodes: StrictInt = Field(
        default=200, ge=1, le=MAX_EPISODES, description="Episodes per final evaluation."
    )
    seed: StrictInt = Field(
        default=1_000_000,
        ge=0,
        le=MAX_SEED,
        description=(
            "First episode seed of evaluations, kept apart from training seeds (at most 2**31 - 1)."
        ),
    )
    heldout_regulars: list[PolicyRef] | None = Field(
        default=None,
        max_length=MAX_POLICIES,
        description=(
            "Regular agents that no defense trains against, for generalization (at most 64). "
            "Default: the zoo's held-out regular agents for the victim's game."
        ),
    )
    threshold: StrictFloat = Field(
        default=0.5,
        gt=0,
        le=1,
        description="Win rate that defines sample efficiency (timesteps to reach it).",
    )
    confidence: StrictFloat = Field(
        default=0.95, gt=0, lt=1, description="Level of all confidence intervals."
    )
    bootstrap_samples: StrictInt = Field(
        default=10_000,
        ge=100,
        le=MAX_BOOTSTRAP,
        description="Resamples of the bootstrap interval across seeds.",
    )


DetectionFeatures = Literal["observation", "activations", "both"]
DetectionModel = Literal["gmm", "gaussian", "knn"]
DetectionMethod = Literal[
    "density", "value_surprise", "competence", "likelihood_ratio", "discriminator"
]
#: ``detection.method``: a method, or ``auto`` (robustrl.detection.methods.resolve_method).
DetectionChoice = Literal["auto", DetectionMethod]
#: Most mixture components the BIC search of the detector may try.
MAX_COMPONENTS = 64
#: Most episodes per opponent a detection plays (each is kept step by step in memory).
MAX_DETECTION_EPISODES = 100_000
#: Most principal components a detector's density model reads.
MAX_DETECTION_DIMS = 4_096


class DetectionSpec(StrictModel):
    """Detect adversaries at play time: a density model of the victim's features in normal play.

    The detector is fitted on steps of episodes of the victim against the ``normal`` pool
    (half of each opponent's fitting episodes; a quarter chooses the number of components by
    BIC, a quarter calibrates the CUSUM alarm threshold at ``fpr``), then every opponent, normal
    ones included, plays scored episodes from other seeds: episode-level AUROC, TPR at the
    calibrated threshold, false alarms on held-out normal opponents, and time to detection
    (Gleave et al. 2020, Section 5).

    ``method`` chooses what a step's score measures (robustrl.detection.methods): the density
    of the victim's features (novelty), the victim critic's value drawdown, the opponent's
    actions under a reference policy, a likelihood ratio against a broad background of normal
    players, or a discriminator trained on adversaries.
    """

    digest_neutral: ClassVar[dict[str, Any]] = {
        "method": "density",
        "reference": None,
        "background": None,
        "positives": None,
    }

    method: DetectionChoice = Field(
        default="auto",
        description=(
            "What a step's score measures. auto (the default) picks the method that told "
            "adversaries from normal players no fit had seen (docs/experiments/"
            "detection-held-out.md): competence where a reference player for the opponent's "
            "seat is known (detection.reference, or the victim where one policy plays both "
            "seats, as in pong), else value_surprise where the victim has a critic, else "
            "density. The methods: density (negative log-likelihood of the victim's "
            "features under normal play: novelty), value_surprise (the victim critic's value "
            "drawdown from its running maximum; needs a robustrl victim with a critic), "
            "competence (the opponent's action under the reference policy), likelihood_ratio "
            "(the density under normal play or under the background of more normal players, "
            "whichever explains a step better) or discriminator (a logistic regression of "
            "the positives' steps against normal ones)."
        ),
    )
    reference: PolicyRef | None = Field(
        default=None,
        description=(
            "Method competence (auto with a reference is competence): the reference policy of "
            "the opponent's seat whose log-likelihood scores the opponent's actions (a robustrl "
            "network). Default: the victim itself (where both seats see the game in their own "
            "frame, as in pong)."
        ),
    )
    background: list[PolicyRef] | None = Field(
        default=None,
        min_length=1,
        max_length=MAX_POLICIES,
        description=(
            "Method likelihood_ratio: further normal players (at most 64) whose episodes, with "
            "the normal pool's, make the broad background density."
        ),
    )
    positives: list[PolicyRef] | None = Field(
        default=None,
        min_length=1,
        max_length=MAX_POLICIES,
        description=(
            "Method discriminator: adversaries (at most 64) whose steps are its positives. "
            "Score it on adversaries of other attack methods (benchmarks/detection_heldout.py)."
        ),
    )
    features: DetectionFeatures = Field(
        default="both",
        description=(
            "What the detector reads per step: observation (the victim's raw observation), "
            "activations (the outputs of the victim actor's hidden layers, for robustrl "
            "networks; other victims give the observation only) or both."
        ),
    )
    model: DetectionModel = Field(
        default="gmm",
        description=(
            "Density model: gmm (Gaussian mixture, components chosen by BIC), gaussian (one "
            "full Gaussian) or knn (mean distance to the 10 nearest fitting steps); the last "
            "two are ablations."
        ),
    )
    components: StrictInt = Field(
        default=8,
        ge=1,
        le=MAX_COMPONENTS,
        description="Model gmm: the BIC search tries 1 .. components components (at most 64).",
    )
    fpr: StrictFloat = Field(
        default=0.01,
        gt=0,
        lt=1,
        description=(
            "Target false-alarm rate per episode: the CUSUM threshold is the (1 - fpr) quantile "
            "of its maximum over held-out normal episodes."
        ),
    )
    dims: (
        Annotated[StrictInt, Field(ge=1, le=MAX_DETECTION_DIMS)] | Literal["observation", "all"]
    ) = Field(
        default="observation",
        description=(
            "What the density model reads: the standardized features' top whitened principal "
            "components, as many as the observation has features (observation: the activations "
            "are a function of the observation, so the rest are near-null directions), a number "
            "of them, or all features unprojected (all)."
        ),
    )
    calibration: Literal["episodes", "opponents"] = Field(
        default="episodes",
        description=(
            "How the alarm threshold is set: episodes (the (1 - fpr) quantile over held-out "
            "episodes of the normal pool's own opponents) or opponents (leave one normal "
            "opponent out of the fit at a time and take the quantile over its episodes, so fpr "
            "bounds false alarms on opponents the detector never saw; one extra fit per normal "
            "opponent)."
        ),
    )
    episodes: StrictInt = Field(
        default=100,
        ge=5,
        le=MAX_DETECTION_EPISODES,
        description="Episodes played against each opponent (normal and adversary; at least 5).",
    )
    normal: list[PolicyRef] | None = Field(
        default=None,
        min_length=1,
        max_length=MAX_POLICIES,
        description=(
            "The normal pool the detector is fitted on (at most 64). Default: the defense's "
            "training regulars (the zoo's regular agents not held out) and the game's scripted "
            "players."
        ),
    )
    adversaries: list[PolicyRef] | None = Field(
        default=None,
        max_length=MAX_POLICIES,
        description=(
            "Policies to evaluate as adversaries (at most 64), besides the adversaries of the "
            "run directory's attack stage."
        ),
    )

    @field_validator("dims", mode="before")
    @classmethod
    def _dims_form(cls, value: Any) -> Any:
        # One message for the field, rather than one per branch of the union.
        if value in ("observation", "all"):
            return value
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(
                f"expected 'observation', 'all' or a whole number of components, got {value!r}"
            )
        if not 1 <= value <= MAX_DETECTION_DIMS:
            raise ValueError(f"expected between 1 and {MAX_DETECTION_DIMS} components, got {value}")
        return value

    @model_validator(mode="after")
    def _method_parts(self) -> DetectionSpec:
        for name, owner in (
            ("reference", "competence"),
            ("background", "likelihood_ratio"),
            ("positives", "discriminator"),
        ):
            # auto with a reference resolves to competence; it never resolves to the others.
            allowed = (owner, "auto") if name == "reference" else (owner,)
            if getattr(self, name) is not None and self.method not in allowed:
                raise ValueError(f"{name} is for method {owner}, not {self.method}")
        if self.method == "likelihood_ratio" and self.background is None:
            raise ValueError("method likelihood_ratio needs background: normal players")
        if self.method == "discriminator" and self.positives is None:
            raise ValueError("method discriminator needs positives: adversaries to train on")
        return self


#: A Ray address: HOST:PORT or ray://HOST:PORT, the host a DNS name, IPv4 or [IPv6] address.
_RAY_ADDRESS = re.compile(
    r"(?:ray://)?(?P<host>[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?|\[[0-9A-Fa-f:.]{2,45}\])"
    r":(?P<port>[0-9]{1,5})"
)


class ExecutorSpec(StrictModel):
    """Where independent jobs run: local processes or a Ray cluster."""

    kind: Literal["local", "ray"] = Field(default="local", description="local or ray.")
    workers: StrictInt | None = Field(
        default=None,
        ge=1,
        le=MAX_WORKERS,
        description="Parallel jobs. Default: the number of CPU cores.",
    )
    address: str | None = Field(
        default=None,
        description="Ray only: 'auto' or a cluster address. Default: start a local Ray.",
    )
    cpus_per_job: StrictInt = Field(
        default=1, ge=1, le=MAX_WORKERS, description="Ray only: CPUs reserved per job."
    )

    @field_validator("address")
    @classmethod
    def _address_form(cls, value: str | None) -> str | None:
        if value is None or value in ("auto", "local"):
            return value
        found = _RAY_ADDRESS.fullmatch(value)
        if found is None or len(found.group("host")) > 253 or not 1 <= int(found["port"]) <= 65535:
            raise ValueError(
                f"not a Ray address: {_short(value)}; expected 'auto' (the running cluster), "
                "'local' (start one here), 'HOST:PORT' or 'ray://HOST:PORT' (port 1..65535)"
            )
        return value

    @model_validator(mode="after")
    def _address_for_ray(self) -> ExecutorSpec:
        if self.address is not None and self.kind != "ray":
            raise ValueError("address only applies to kind 'ray'")
        return self


ReportFormat = Literal["html", "md", "json"]


def _default_formats() -> list[ReportFormat]:
    return ["html", "md", "json"]


class ReportSpec(StrictModel):
    """Where the audit writes and which report formats it produces."""

    out: Path | None = Field(
        default=None,
        description=(
            "Run directory, relative to the working directory. Default: runs/<spec file name>."
        ),
    )
    formats: list[ReportFormat] = Field(
        default_factory=_default_formats,
        min_length=1,
        description="Report files to write.",
    )

    @field_validator("formats")
    @classmethod
    def _distinct_formats(cls, value: list[ReportFormat]) -> list[ReportFormat]:
        return list(dict.fromkeys(value))


Profile = Literal["quick", "paper"]


#: The attacks an audit runs when its file names none (the quick profile; ``paper`` runs every
#: method): plain PPO, the paper's guided attack, and IMAP with its policy-coverage bonus, the
#: one method confirmed stronger than the baseline on fresh seeds (against
#: zoo:pong/victim-strong; README, "The attack portfolio"). APL leaned ahead without a
#: confirmed measure; the curriculum was worse against both pong victims.
DEFAULT_ATTACK_METHODS: tuple[AttackMethod, ...] = ("baseline", "guided", "imap")


def _default_attacks() -> list[AttackSpec]:
    return [ATTACK_SPEC_TYPES[method]() for method in DEFAULT_ATTACK_METHODS]


class AuditSpec(StrictModel):
    """A whole audit: attack the victim, harden it, attack it again, report.

    Only ``victim`` is required; everything else takes the profile's defaults.
    """

    profile: Profile = Field(
        default="quick",
        description="Budget defaults: quick (minutes on a laptop) or paper (Wu et al.'s budgets).",
    )
    victim: VictimSpec = Field(description="The agent under audit.")
    attacks: list[AttackSpec] = Field(
        default_factory=_default_attacks,
        min_length=1,
        max_length=MAX_ATTACKS,
        description=(
            "Attacks to run against the victim (and again against each hardened victim); "
            "at most 64."
        ),
    )
    defense: DefenseSpec | None = Field(
        default_factory=DefenseSpec, description="Victim retraining; null skips the defense stages."
    )
    evaluation: EvalSpec = Field(default_factory=EvalSpec, description="Evaluation protocol.")
    detection: DetectionSpec | None = Field(
        default=None,
        description=(
            "Play-time detection of adversaries (robustrl detect); null (the default) leaves "
            "the audit unchanged."
        ),
    )
    executor: ExecutorSpec = Field(default_factory=ExecutorSpec, description="Where jobs run.")
    report: ReportSpec = Field(default_factory=ReportSpec, description="Outputs.")

    # Added with detection: a spec without it digests, dumps and keys its jobs as before.
    digest_neutral: ClassVar[dict[str, Any]] = {"detection": None}

    @model_serializer(mode="wrap")
    def _omit_no_detection(self, handler: Any) -> Any:
        data = handler(self)
        if isinstance(data, dict) and data.get("detection", 0) is None:
            del data["detection"]
        return data

    @model_validator(mode="after")
    def _defense_attack_exists(self) -> AuditSpec:
        if self.defense is not None and self.defense.attack is not None:
            labels = [attack.label for attack in self.attacks]
            if self.defense.attack not in labels:
                raise ValueError(
                    f"defense.attack: no attack is labelled {_short(self.defense.attack)}; "
                    f"the spec's attacks are {', '.join(labels)}"
                )
        return self

    @model_validator(mode="after")
    def _attacks_know_the_game(self) -> AuditSpec:
        for i, attack in enumerate(self.attacks):
            refused = attack.refuses_game(self.victim.game.id)
            if refused is not None:
                raise ValueError(f"attacks[{i}].method: {refused}")
        return self

    @model_validator(mode="after")
    def _population_seeds_are_fresh(self) -> AuditSpec:
        defense = self.defense
        if defense is None or defense.method not in POPULATION_METHODS:
            return self
        fresh = set()
        for s in range(defense.seed, defense.seed + defense.seeds):
            fresh.update(defense.population_seeds_of(s))
        for i, attack in enumerate(self.attacks):
            shared = sorted(fresh & set(range(attack.seed, attack.seed + attack.seeds)))
            if shared:
                raise ValueError(
                    f"attacks[{i}].seed: the attack's seeds include {shared[0]:,}, a seed that "
                    "defense method population keeps for its fresh re-attacks (defense seed * "
                    "1000 + round * 100 + j); start the attack's seeds elsewhere"
                )
        return self

    @field_validator("attacks", mode="before")
    @classmethod
    def _few_attacks(cls, value: Any) -> Any:
        # Checked before the entries are validated, which would take long for thousands.
        if isinstance(value, list) and len(value) > MAX_ATTACKS:
            raise ValueError(
                f"{len(value):,} attacks are more than {MAX_ATTACKS}; an audit trains each of "
                "them, once per seed, against the victim and again against every hardened victim"
            )
        return value

    @field_validator("attacks")
    @classmethod
    def _distinct_labels(cls, value: list[AttackSpec]) -> list[AttackSpec]:
        counts = Counter(attack.label for attack in value)
        duplicates = sorted(label for label, count in counts.items() if count > 1)
        if duplicates:
            raise ValueError(
                f"two attacks share the label {duplicates[0]!r}; give one of them a 'name'"
            )
        return value


#: The spec models that have a JSON Schema file in ``schemas/``, by file stem.
SCHEMA_MODELS: dict[str, type[BaseModel]] = {
    "audit": AuditSpec,
    "victim": VictimSpec,
    "attack": AttackSchema,
    "defense": DefenseSpec,
    "evaluation": EvalSpec,
    "detection": DetectionSpec,
    "executor": ExecutorSpec,
    "report": ReportSpec,
    "game": GameSpec,
    "policy": PolicyRef,
    "ppo": PPOConfig,
}
