"""Actor-critic MLPs: Gaussian (Box) or Categorical (Discrete) actors with a value tower.

A Discrete actor may be *masked*: its architecture names the slice of the observation that
holds the game's legal-move mask (``action_mask``, 1 legal, 0 illegal; turn-based board
games), and every output of the actor (sampling, log-probabilities, entropy, the mode, the
raw logits the guided attack reads) gives illegal moves zero probability. The mask travels in
the observation, so every caller that hands a policy its observations hands it the mask.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np
import torch
from gymnasium import spaces
from torch import nn
from torch.distributions import Categorical, Normal

from robustrl.errors import PolicyLoadError
from robustrl.games.base import action_mask_slice
from robustrl.numbers import finite_float, shown
from robustrl.policies.normalizer import RunningNorm

_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)
#: The constant of ``torch.distributions.Normal.log_prob``, computed as it computes it.
_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))

ACTIVATIONS: dict[str, type[nn.Module]] = {
    "tanh": nn.Tanh,
    "relu": nn.ReLU,
    "elu": nn.ELU,
    "silu": nn.SiLU,
}


@dataclass(frozen=True)
class ActionSpec:
    """What a policy outputs: ``box`` actions of ``shape`` in [low, high], or ``discrete`` n."""

    kind: Literal["box", "discrete"]
    shape: tuple[int, ...] = ()
    low: tuple[float, ...] = ()
    high: tuple[float, ...] = ()
    n: int = 0

    @classmethod
    def from_space(cls, space: spaces.Space) -> ActionSpec:
        """The spec of a gymnasium Box or Discrete space."""
        if isinstance(space, spaces.Box):
            return cls(
                "box",
                tuple(int(d) for d in space.shape),
                tuple(float(v) for v in np.asarray(space.low).ravel()),
                tuple(float(v) for v in np.asarray(space.high).ravel()),
            )
        if isinstance(space, spaces.Discrete):
            return cls("discrete", n=int(space.n))
        raise PolicyLoadError(f"unsupported action space {space}: only Box and Discrete")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ActionSpec:
        """Inverse of :meth:`to_dict` (as stored on a card)."""
        return cls(
            data["kind"],
            tuple(data.get("shape", ())),
            tuple(data.get("low", ())),
            tuple(data.get("high", ())),
            int(data.get("n", 0)),
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form for cards."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @property
    def size(self) -> int:
        """Output width of the actor head."""
        return self.n if self.kind == "discrete" else math.prod(self.shape)


#: The logit an illegal move gets: exp() of it is exactly 0 in float32, and 0 * it is 0, so
#: probabilities, log-probabilities of legal moves and the entropy are those of the legal moves
#: alone (-inf would make the entropy's 0 * -inf a NaN).
ILLEGAL_LOGIT = -1e9


def mask_logits(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``logits`` with every action whose ``mask`` entry is not above 0.5 set to ILLEGAL_LOGIT.

    A row whose mask allows nothing is left as it is: a turn-based game hands the seat that is
    not to move an all-zero mask, and the game ignores what that seat plays.
    """
    legal = mask > 0.5
    legal = legal | ~legal.any(-1, keepdim=True)
    return logits.masked_fill(~legal, ILLEGAL_LOGIT)


def mlp(sizes: list[int], activation: str, out_gain: float) -> nn.Sequential:
    """An MLP with orthogonal init: sqrt(2) gain on hidden layers, ``out_gain`` on the last."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        linear = nn.Linear(sizes[i], sizes[i + 1])
        last = i == len(sizes) - 2
        nn.init.orthogonal_(linear.weight, out_gain if last else math.sqrt(2))
        nn.init.zeros_(linear.bias)
        layers.append(linear)
        if not last:
            layers.append(ACTIVATIONS[activation]())
    return nn.Sequential(*layers)


@dataclass(frozen=True)
class Architecture:
    """Everything needed to rebuild an :class:`ActorCritic` before loading its weights."""

    obs_dim: int
    action: ActionSpec
    hidden_sizes: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    critic: bool = True
    normalize_obs: bool = True
    log_std_init: float = 0.0
    #: ``(start, stop)`` of the observation's legal-move mask (Discrete actors), or None.
    action_mask: tuple[int, int] | None = None
    #: The observation normalizer (``normalize_obs``): normalized observations are clipped to
    #: ``[-obs_clip, obs_clip]``, and the std is ``sqrt(max(var, obs_var_floor) + obs_epsilon)``
    #: (see :class:`~robustrl.policies.normalizer.RunningNorm`). Cards store them only where
    #: they differ from these defaults, so older cards load as they always did.
    obs_clip: float = 10.0
    obs_epsilon: float = 1e-8
    obs_var_floor: float = 0.0
    #: The observation features the towers read, in order (an observation convention other
    #: than robustrl's, see :mod:`robustrl.policies.conventions`), or None for all of them.
    input_index: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        if not (self.obs_clip > 0 and self.obs_epsilon >= 0 and self.obs_var_floor >= 0):
            raise PolicyLoadError(
                f"the observation normalizer needs obs_clip > 0 and obs_epsilon, obs_var_floor "
                f">= 0 (got {self.obs_clip}, {self.obs_epsilon}, {self.obs_var_floor})"
            )
        if self.obs_epsilon == 0 and self.obs_var_floor == 0 and self.normalize_obs:
            raise PolicyLoadError(
                "the observation normalizer needs obs_epsilon > 0 or obs_var_floor > 0 "
                "(a zero variance would divide by zero)"
            )
        index = self.input_index
        if index is not None and (not index or not all(0 <= i < self.obs_dim for i in index)):
            raise PolicyLoadError(
                f"the observation index must hold indices in [0, {self.obs_dim}), one per "
                "feature the network reads"
            )
        if self.action_mask is None:
            return
        start, stop = self.action_mask
        if self.action.kind != "discrete" or stop - start != self.action.n:
            raise PolicyLoadError(
                f"an action mask of {stop - start} entries needs a Discrete action of as many "
                f"choices, not {self.action.kind} {self.action.size}"
            )
        if not 0 <= start < stop <= self.obs_dim:
            raise PolicyLoadError(
                f"the action mask [{start}, {stop}) lies outside the {self.obs_dim}-dim observation"
            )

    @property
    def input_dim(self) -> int:
        """How many features the towers read: the input index's length, else ``obs_dim``."""
        return self.obs_dim if self.input_index is None else len(self.input_index)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form for cards (``action_mask`` and ``input_index`` only where set)."""
        data = asdict(self)
        data["action"] = self.action.to_dict()
        data["hidden_sizes"] = list(self.hidden_sizes)
        if self.action_mask is None:
            del data["action_mask"]  # cards of unmasked policies stay as they were
        else:
            data["action_mask"] = list(self.action_mask)
        for key, default in _NORMALIZER_DEFAULTS.items():
            if data[key] == default:
                del data[key]  # likewise: only imported normalizers record these
        if self.input_index is None:
            del data["input_index"]
        else:
            data["input_index"] = list(self.input_index)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Architecture:
        """Inverse of :meth:`to_dict`; PolicyLoadError when a field is missing or wrong (or
        the card describes another kind of network: ``"kind": "lstm"``)."""
        if data.get("kind", "mlp") != "mlp":
            raise PolicyLoadError(
                f"the policy card describes a {data.get('kind')!r} network, not a feed-forward one"
            )
        try:
            return cls(
                obs_dim=int(data["obs_dim"]),
                action=ActionSpec.from_dict(data["action"]),
                hidden_sizes=tuple(int(h) for h in data["hidden_sizes"]),
                activation=str(data.get("activation", "tanh")),
                critic=bool(data.get("critic", True)),
                normalize_obs=bool(data.get("normalize_obs", True)),
                log_std_init=finite_number(data.get("log_std_init", 0.0), "log_std_init"),
                action_mask=_mask_range(data.get("action_mask")),
                **{
                    key: finite_number(data.get(key, default), key)
                    for key, default in _NORMALIZER_DEFAULTS.items()
                },
                input_index=_index(data.get("input_index")),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise PolicyLoadError(f"the policy card's architecture is incomplete: {exc}") from exc


#: The normalizer fields of :class:`Architecture` and their defaults.
_NORMALIZER_DEFAULTS: dict[str, float] = {
    "obs_clip": 10.0,
    "obs_epsilon": 1e-8,
    "obs_var_floor": 0.0,
}


def finite_number(value: Any, key: str) -> float:
    """A card's number as a finite float; ValueError naming ``key`` otherwise."""
    if isinstance(value, bool):
        raise ValueError(f"{key} must be a number, not {value!r}")
    number = finite_float(value)
    if number is None:
        raise ValueError(f"{key} must be a finite number, not {shown(value)}")
    return number


def _mask_range(value: Any) -> tuple[int, int] | None:
    """A card's ``action_mask`` entry as ``(start, stop)``; ValueError if it is not two ints."""
    if value is None:
        return None
    start, stop = value
    return int(start), int(stop)


def _index(value: Any) -> tuple[int, ...] | None:
    """A card's ``input_index`` entry as a tuple of ints; ValueError if it is not ints."""
    if value is None:
        return None
    if not isinstance(value, list) or not all(isinstance(i, int) for i in value):
        raise ValueError("input_index must be a list of integers")
    return tuple(value)


def mask_range(layout: Any, action_space: spaces.Space) -> tuple[int, int] | None:
    """The ``action_mask`` slice of a seat's observation layout, for a Discrete action; None
    where the layout has none (or the action is not Discrete)."""
    sl = None if layout is None else action_mask_slice(layout, action_space)
    return None if sl is None else (int(sl.start), int(sl.stop))


def architecture_for(
    observation_space: spaces.Box,
    action_space: spaces.Space,
    config: Any,
    critic: bool = True,
    layout: Any = None,
) -> Architecture:
    """The architecture a :class:`~robustrl.specs.PPOConfig` asks for, for one seat's spaces.

    ``layout`` is the seat's :class:`~robustrl.games.ObsLayout`: where it has an
    ``action_mask`` slice, the actor is masked by it.
    """
    return Architecture(
        obs_dim=int(np.prod(observation_space.shape)),
        action=ActionSpec.from_space(action_space),
        hidden_sizes=tuple(config.hidden_sizes),
        activation=config.activation,
        critic=critic,
        normalize_obs=config.normalize_obs,
        log_std_init=config.log_std_init,
        action_mask=mask_range(layout, action_space),
    )


def forward_layers(layers: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """``layers(x)`` through each layer's ``forward``: the same operations, without
    ``nn.Module.__call__``'s hook machinery (a third of a small network's time at batch 64)."""
    for layer in layers:
        x = layer.forward(x)
    return x


class ActorCritic(nn.Module):
    """Separate policy and value towers over a shared running observation normalizer.

    ``forward(obs)`` returns the deterministic action (the Gaussian mean, or class
    probabilities' argmax) on raw observations, which is what TorchScript exports.
    """

    def __init__(self, arch: Architecture) -> None:
        super().__init__()
        if arch.activation not in ACTIVATIONS:
            raise PolicyLoadError(f"unknown activation {arch.activation!r}")
        self.arch = arch
        hidden = list(arch.hidden_sizes)
        self.normalizer = (
            RunningNorm(arch.obs_dim, arch.obs_clip, arch.obs_epsilon, arch.obs_var_floor)
            if arch.normalize_obs
            else nn.Identity()
        )
        width = arch.input_dim
        self.actor = mlp([width, *hidden, arch.action.size], arch.activation, 0.01)
        self.critic = mlp([width, *hidden, 1], arch.activation, 1.0) if arch.critic else None
        # Not saved with the weights: the card's architecture holds it.
        index = torch.as_tensor(arch.input_index or [], dtype=torch.long)
        self.input_index: torch.Tensor  # declared for mypy: the buffer's type
        self.register_buffer("input_index", index, persistent=False)
        self._reindex = arch.input_index is not None
        self.is_discrete = arch.action.kind == "discrete"
        self.mask_slice = slice(*arch.action_mask) if arch.action_mask is not None else None
        if not self.is_discrete:
            self.log_std = nn.Parameter(torch.full((arch.action.size,), arch.log_std_init))

    # -- building blocks -------------------------------------------------------------------

    def normalize(self, obs: torch.Tensor) -> torch.Tensor:
        """Observations as the towers see them (normalized, then in the policy's own
        convention where its architecture has an input index)."""
        x = self.normalizer.forward(obs)
        if self._reindex:
            x = x.index_select(-1, self.input_index)
        return x

    @staticmethod
    def _tower(tower: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
        return forward_layers(tower, x)

    def _masked(self, out: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        """The actor's output with illegal moves masked (unchanged for unmasked policies)."""
        if self.mask_slice is None:
            return out
        return mask_logits(out, obs[..., self.mask_slice])

    def head(self, obs: torch.Tensor) -> torch.Tensor:
        """The actor's raw output on raw observations: the mean action (Box) or logits
        (masked: illegal moves at :data:`ILLEGAL_LOGIT`)."""
        return self._masked(self._tower(self.actor, self.normalize(obs)), obs)

    def distribution(self, obs: torch.Tensor) -> Normal | Categorical:
        """The action distribution at raw observations."""
        out = self.head(obs)
        if self.is_discrete:
            return Categorical(logits=out)
        return Normal(out, self.log_std.exp().expand_as(out))

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        """State values (B,); requires a critic."""
        if self.critic is None:
            raise RuntimeError("this policy has no critic; add one with with_fresh_critic()")
        return self._tower(self.critic, self.normalize(obs)).squeeze(-1)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Deterministic actions for raw observations."""
        out = self.head(obs)
        return out.argmax(-1) if self.is_discrete else out

    # -- acting and learning ---------------------------------------------------------------

    def sample(
        self, obs: torch.Tensor, deterministic: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Actions and their log-probabilities (the log-prob of the mode when deterministic)."""
        dist = self.distribution(obs)
        if deterministic:
            # A Categorical exactly when self.is_discrete.
            action = dist.probs.argmax(-1) if isinstance(dist, Categorical) else dist.mean
        else:
            action = dist.sample()
        return action, self.log_prob(dist, action)

    def act(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sampled actions, their log-probabilities and the state values, in one pass.

        The rollout's hot path: the observations are normalized once for both towers, and the
        Gaussian is written out (the same operations, in the same order, as
        ``torch.distributions.Normal``'s ``sample`` and ``log_prob``, without its argument
        checks), so the numbers equal :meth:`sample` followed by :meth:`value`.
        """
        if self.critic is None:
            raise RuntimeError("this policy has no critic; add one with with_fresh_critic()")
        x = self.normalize(obs)
        out = self._masked(self._tower(self.actor, x), obs)
        value = self._tower(self.critic, x).squeeze(-1)
        if self.is_discrete:
            dist = Categorical(logits=out)
            action = dist.sample()
            return action, dist.log_prob(action), value
        scale = self.log_std.exp().expand_as(out)
        action = torch.normal(out, scale)
        logp = -((action - out) ** 2) / (2 * scale**2) - scale.log() - _LOG_SQRT_2PI
        return action, logp.sum(-1), value

    def mean_action(self, obs: torch.Tensor) -> torch.Tensor:
        """The deterministic action: the Gaussian mean, or the most likely class.

        Equal to ``sample(obs, deterministic=True)[0]`` without building the distribution.
        """
        out = self.head(obs)
        if self.is_discrete:
            return Categorical(logits=out).probs.argmax(-1)
        return out

    def log_prob(self, dist: Normal | Categorical, action: torch.Tensor) -> torch.Tensor:
        """Log-probability of a batch of actions (summed over action dimensions)."""
        logp = dist.log_prob(action)
        return logp if self.is_discrete else logp.sum(-1)

    def evaluate(self, obs: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Log-prob, entropy and value of stored actions, for the PPO update.

        Written out rather than through torch.distributions: this is the update's hot path,
        and it normalizes the observations once for both towers.
        """
        logp, entropy, value, _ = self.evaluate_with_head(obs, action)
        return logp, entropy, value

    def evaluate_with_head(
        self, obs: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, ...]:
        """:meth:`evaluate` plus the actor's raw output (mean action or logits), in one pass."""
        x = self.normalize(obs)
        out = self._masked(self._tower(self.actor, x), obs)
        if self.critic is None:
            raise RuntimeError("this policy has no critic; add one with with_fresh_critic()")
        value = self._tower(self.critic, x).squeeze(-1)
        if self.is_discrete:
            logits = out - out.logsumexp(-1, keepdim=True)
            logp = logits.gather(-1, action.long().unsqueeze(-1)).squeeze(-1)
            entropy = -(logits.exp() * logits).sum(-1)
            return logp, entropy, value, out
        log_std = self.log_std.expand_as(out)
        z = (action - out) * torch.exp(-log_std)
        logp = (-0.5 * z.square() - log_std - _HALF_LOG_2PI).sum(-1)
        entropy = (log_std + 0.5 + _HALF_LOG_2PI).sum(-1)
        return logp, entropy, value, out

    def with_fresh_critic(self, seed: int = 0) -> ActorCritic:
        """A copy of this policy with a newly initialized value tower (for critic-less victims)."""
        torch.manual_seed(seed)
        arch = Architecture(**{**self.arch.__dict__, "critic": True})
        clone = ActorCritic(arch)
        state = {k: v for k, v in self.state_dict().items() if not k.startswith("critic.")}
        clone.load_state_dict(state, strict=False)
        return clone
