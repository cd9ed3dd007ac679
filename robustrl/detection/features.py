"""Per-step features of the victim: its raw observation and its actor's hidden activations,
its critic's value, or the opponent's action scored by an independent reference policy.

For a robustrl network (:class:`~robustrl.policies.actor_critic.ActorCritic`, which is also how
SB3 victims load) the activations are each hidden layer's output after its activation function,
computed on the normalized observation exactly as the victim computes them. A recurrent (LSTM)
victim's are its policy tower's layers before the cell and the cell's output, and its value the
value tower's: both depend on what the victim saw earlier in the episode, so they are read step
by step with one memory per environment (:class:`RecurrentReader`), told where episodes end as
the victim is. Other victims (TorchScript, scripted, Python) expose no layers: they give the
observation only, and the detector's metadata says so.

Two kinds serve the methods that read exploitation rather than novelty: ``value`` (one block,
the victim critic's state value, for the value-surprise method) and ``competence`` (one block,
the negative log-likelihood of the opponent's applied action under a reference policy playing
the opponent's seat, for the opponent-competence method).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch

from robustrl.errors import InputFileError
from robustrl.policies.actor_critic import ACTIVATIONS, ActorCritic
from robustrl.policies.recurrent import LSTMActorCritic, Trainable
from robustrl.rl.recurrent import Memory

FeatureKind = Literal["observation", "activations", "both", "value", "competence"]
#: The kinds that read the victim's observation or activations (the density-style methods).
STATE_KINDS = ("observation", "activations", "both")
#: Standard deviations below this are raised to it, so constant features do not divide by 0.
STD_FLOOR = 1e-6


def hidden_sizes(module: Trainable) -> list[int]:
    """Widths of the actor's hidden layers, in order (a recurrent actor's: the layers before
    the cell, then the cell)."""
    return list(module.arch.hidden_sizes)


@torch.inference_mode()
def actor_activations(module: ActorCritic, obs: np.ndarray) -> np.ndarray:
    """The actor's hidden activations (N, sum of hidden widths) at raw observations ``obs``:
    every hidden layer's output after its activation, on the normalized observation."""
    x = module.normalize(torch.as_tensor(np.asarray(obs, dtype=np.float32)))
    outputs = []
    activation = tuple(ACTIVATIONS.values())
    for layer in module.actor:
        x = layer.forward(x)
        if isinstance(layer, activation):
            outputs.append(x)
    return torch.cat(outputs, dim=-1).numpy().astype(np.float64)


@dataclass(frozen=True)
class FeatureLayout:
    """What a feature vector holds: named blocks (``observation``, ``actor.0``, ...) in order."""

    kind: FeatureKind
    blocks: tuple[tuple[str, int], ...]

    @property
    def dim(self) -> int:
        """Length of a feature vector."""
        return sum(size for _, size in self.blocks)

    @property
    def uses_activations(self) -> bool:
        """True when the features include the actor's hidden activations."""
        return any(name.startswith("actor.") for name, _ in self.blocks)

    @property
    def activation_dim(self) -> int:
        """Length of the activation part."""
        return sum(size for name, size in self.blocks if name.startswith("actor."))

    @property
    def needs_network(self) -> bool:
        """True when computing the features needs the victim's network (activations, value)."""
        return self.uses_activations or self.kind == "value"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"kind": self.kind, "blocks": [[name, size] for name, size in self.blocks]}

    @classmethod
    def from_dict(cls, data: Any, source: str) -> FeatureLayout:
        """Inverse of :meth:`to_dict`; InputFileError naming ``source`` when malformed."""
        try:
            kind = data["kind"]
            blocks = tuple((str(name), int(size)) for name, size in data["blocks"])
        except (KeyError, TypeError, ValueError) as exc:
            raise InputFileError(f"{source}: malformed feature layout ({exc})") from exc
        if kind not in (*STATE_KINDS, "value", "competence") or not blocks:
            raise InputFileError(f"{source}: malformed feature layout {data!r}")
        if any(size < 1 for _, size in blocks):
            raise InputFileError(f"{source}: feature layout with an empty block {data!r}")
        return cls(kind, blocks)


def layout_for(kind: FeatureKind, obs_dim: int, module: Trainable | None) -> FeatureLayout:
    """The features of ``kind`` a victim offers: without a robustrl network, the observation
    only (``kind`` becomes ``observation``)."""
    if module is None or kind == "observation":
        return FeatureLayout("observation", (("observation", obs_dim),))
    layers = tuple((f"actor.{i}", size) for i, size in enumerate(hidden_sizes(module)))
    if kind == "activations":
        return FeatureLayout("activations", layers)
    return FeatureLayout("both", (("observation", obs_dim), *layers))


#: The one-block layouts of the value-surprise and opponent-competence methods.
VALUE_LAYOUT = FeatureLayout("value", (("value", 1),))
COMPETENCE_LAYOUT = FeatureLayout("competence", (("opponent_nll", 1),))


@torch.inference_mode()
def critic_values(module: ActorCritic, obs: np.ndarray) -> np.ndarray:
    """The victim critic's state values (N,) at raw observations; ValueError without a
    critic."""
    if module.critic is None:
        raise ValueError("the victim's network has no critic: value surprise needs one")
    x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
    return module.value(x).numpy().astype(np.float64)


@torch.inference_mode()
def action_nll(reference: ActorCritic, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """-log pi_ref(action | obs) (N,) of the opponent's applied actions under ``reference``,
    a policy of the opponent's seat (a Gaussian's density, or a categorical's probability).

    A masked reference (a turn-based board game) scores 0 on the plies where the opponent's
    legal-move mask allows nothing: that seat is not to move and the game ignores what it
    plays, so its action there says nothing about how it plays."""
    x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
    dist = reference.distribution(x)
    a = torch.as_tensor(np.asarray(actions))
    a = a.reshape(-1).long() if reference.is_discrete else a.reshape(len(x), -1).float()
    nll = (-reference.log_prob(dist, a)).numpy().astype(np.float64)
    if reference.is_discrete and reference.mask_slice is not None:
        moving = (x[:, reference.mask_slice] > 0.5).any(dim=1).numpy()
        nll = np.where(moving, nll, 0.0)
    return nll


class RecurrentReader:
    """A recurrent victim's activations and values, one step of every environment per call,
    with one memory per environment (as :class:`~robustrl.policies.recurrent.RecurrentActor`
    plays it): zeroed where an episode ends (:meth:`episodes_ended`) and for a new game
    (:meth:`forget`, or a call with another number of environments)."""

    per_episode = True

    def __init__(self, module: LSTMActorCritic) -> None:
        self.module = module
        self.memory: Memory | None = None

    @torch.inference_mode()
    def __call__(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """The activations (N, sum of hidden widths) and values (N,; None without a critic)
        of one step's observations (N, obs_dim); advances every memory."""
        module = self.module
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        memory = self.memory
        if memory is None or memory.actor[0].shape[0] != len(x):
            memory = Memory.zeros(module, len(x))
        z = module.normalizer.forward(x)
        outputs, h = [], z
        for layer in module.actor.pre:
            h = layer(h)
            if isinstance(layer, torch.nn.ReLU):
                outputs.append(h)
        actor = module.actor.cell(h, memory.actor)
        outputs.append(actor[0])
        critic, values = memory.critic, None
        if module.critic is not None:
            value, critic = module.critic(z, critic)
            values = value.squeeze(-1).numpy().astype(np.float64)
        self.memory = Memory(actor, critic)
        return torch.cat(outputs, dim=-1).numpy().astype(np.float64), values

    @torch.inference_mode()
    def episodes_ended(self, done: np.ndarray) -> None:
        """Zero the memory of the environments whose episode just ended."""
        if self.memory is not None:
            self.memory = self.memory.kept(torch.as_tensor(~np.asarray(done, dtype=bool))[:, None])

    def forget(self) -> None:
        """A new game: every memory starts from zero."""
        self.memory = None


class FeatureExtractor:
    """Turns a batch of raw victim observations into feature vectors (float64, unstandardized).

    With a recurrent victim whose network the layout reads, each call is one step of every
    environment (it advances the victim's memory): call :meth:`episodes_ended` where episodes
    end and :meth:`forget` for a new game, as for the victim; :meth:`episode` reads one whole
    episode.
    """

    def __init__(
        self,
        layout: FeatureLayout,
        module: Trainable | None = None,
        reference: ActorCritic | None = None,
    ) -> None:
        self.layout = layout
        self.reader = (
            RecurrentReader(module)
            if isinstance(module, LSTMActorCritic) and layout.needs_network
            else None
        )
        self.module = module if isinstance(module, ActorCritic) else None
        self.recurrent = self.reader is not None
        self.reference = reference

    def episodes_ended(self, done: np.ndarray) -> None:
        """A recurrent victim's memory of the environments whose episode ended is zeroed."""
        if self.reader is not None:
            self.reader.episodes_ended(done)

    def forget(self) -> None:
        """A new game: a recurrent victim's memory starts from zero."""
        if self.reader is not None:
            self.reader.forget()

    def episode(
        self,
        obs: np.ndarray,
        opponent_obs: np.ndarray | None = None,
        opponent_actions: np.ndarray | None = None,
    ) -> np.ndarray:
        """The features (steps, dim) of one whole episode's observations (steps, obs_dim): in
        one call, or step by step from an empty memory for a recurrent victim."""
        if self.reader is None:
            return self(obs, opponent_obs=opponent_obs, opponent_actions=opponent_actions)
        self.reader.forget()
        rows = [self(np.asarray(obs)[t : t + 1]) for t in range(len(obs))]
        self.reader.forget()
        return np.concatenate(rows) if rows else np.zeros((0, self.layout.dim))

    def __call__(
        self,
        obs: np.ndarray,
        activations: np.ndarray | Sequence[np.ndarray] | None = None,
        opponent_obs: np.ndarray | None = None,
        opponent_actions: np.ndarray | None = None,
    ) -> np.ndarray:
        """Features (N, dim) of observations (N, obs_dim); ``activations`` (N, hidden total, or
        one array per hidden layer) replaces computing them from the network. The competence
        kind reads ``opponent_obs`` and ``opponent_actions`` (the actions the game applied)."""
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim != 2:
            raise ValueError(f"expected observations of shape (n_envs, obs_dim), got {obs.shape}")
        if self.layout.kind == "value":
            return self._values(obs)[:, None]
        if self.layout.kind == "competence":
            return self._competence(obs, opponent_obs, opponent_actions)[:, None]
        parts = []
        if any(name == "observation" for name, _ in self.layout.blocks):
            parts.append(obs)
        if self.layout.uses_activations:
            parts.append(self._activations(obs, activations))
        features = np.concatenate(parts, axis=1) if len(parts) > 1 else parts[0]
        if features.shape[1] != self.layout.dim:
            raise ValueError(
                f"expected {self.layout.dim} features per step, got {features.shape[1]}"
            )
        return features

    def _values(self, obs: np.ndarray) -> np.ndarray:
        """The victim critic's values (N,)."""
        if self.reader is not None:
            _, values = self.reader(obs)
            if values is None:
                raise ValueError("the victim's network has no critic: value surprise needs one")
            return values
        if self.module is None:
            raise ValueError("this detector reads the victim's critic: load it with the victim")
        return critic_values(self.module, obs)

    def _competence(
        self, obs: np.ndarray, opponent_obs: np.ndarray | None, opponent_actions: np.ndarray | None
    ) -> np.ndarray:
        """The opponent's applied actions' negative log-likelihoods (N,) under the reference."""
        if self.reference is None:
            raise ValueError("this detector scores the opponent: load its reference policy")
        if opponent_obs is None or opponent_actions is None:
            raise ValueError(
                "this detector scores the opponent's play: pass opponent_obs= and "
                "opponent_actions= (the actions the game applied)"
            )
        their = np.asarray(opponent_obs, dtype=np.float64)
        if their.ndim != 2 or len(their) != len(obs):
            raise ValueError(
                f"expected opponent observations of shape ({len(obs)}, dim), got {their.shape}"
            )
        return action_nll(self.reference, their, opponent_actions)

    def _activations(
        self, obs: np.ndarray, activations: np.ndarray | Sequence[np.ndarray] | None
    ) -> np.ndarray:
        """The victim's hidden activations (N, activation dim): given, or read."""
        if activations is None and self.reader is not None:
            acts, _ = self.reader(obs)
        elif activations is None:
            if self.module is None:
                raise ValueError(
                    "this detector reads the victim's activations: pass activations= or "
                    "load it with the victim"
                )
            acts = actor_activations(self.module, obs)
        elif isinstance(activations, np.ndarray):
            acts = np.asarray(activations, dtype=np.float64)
        else:
            acts = np.concatenate([np.asarray(a, dtype=np.float64) for a in activations], -1)
        if acts.shape != (obs.shape[0], self.layout.activation_dim):
            raise ValueError(
                f"expected activations of shape ({obs.shape[0]}, "
                f"{self.layout.activation_dim}), got {acts.shape}"
            )
        return acts


@dataclass(frozen=True)
class Standardizer:
    """``(x - mean) / std`` with the statistics of the normal-play fit split (std floored)."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, features: np.ndarray) -> Standardizer:
        """Mean and standard deviation per feature, std at least :data:`STD_FLOOR`."""
        features = np.asarray(features, dtype=np.float64)
        return cls(features.mean(0), np.maximum(features.std(0), STD_FLOOR))

    def __call__(self, features: np.ndarray) -> np.ndarray:
        """Standardized features."""
        return (np.asarray(features, dtype=np.float64) - self.mean) / self.std


@dataclass(frozen=True)
class Projection:
    """Whitened principal components of standardized normal-play features: ``z = x @ matrix``.

    The actor's activations are a deterministic function of the observation, so the features
    lie near a manifold of the observation's width and the remaining directions carry little
    variance (pong: the top 13 of 141 hold 96.5%, the 48 smallest 0.1% together). A
    full-covariance density over all of them is decided by those near-null directions, in
    which every opponent the fit has not seen deviates (pong, benchmarks/results/detection/:
    the adversaries' AUROC against held-out regular agents 0.09-0.17 with all 141 features,
    0.30-0.43 with the top 13 components, and ``robustrl detect`` 229 s -> 47 s).
    """

    matrix: np.ndarray  # (features, dims): principal axes divided by their standard deviation

    @property
    def dims(self) -> int:
        """Number of components kept."""
        return int(self.matrix.shape[1])

    @classmethod
    def fit(cls, standardized: np.ndarray, dims: int) -> tuple[Projection, float]:
        """The top ``dims`` principal axes of ``standardized`` rows (mean zero), each scaled to
        unit variance, and the share of the variance they explain."""
        x = np.asarray(standardized, dtype=np.float64)
        dims = max(1, min(dims, x.shape[1], x.shape[0]))
        _, singular, axes = np.linalg.svd(x, full_matrices=False)
        scale = np.maximum(singular[:dims] / np.sqrt(len(x)), STD_FLOOR)
        explained = float(np.sum(singular[:dims] ** 2) / max(np.sum(singular**2), 1e-300))
        return cls(np.ascontiguousarray(axes[:dims].T / scale)), explained

    def __call__(self, standardized: np.ndarray) -> np.ndarray:
        """Projected features (N, dims)."""
        return np.asarray(standardized, dtype=np.float64) @ self.matrix
