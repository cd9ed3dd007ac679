"""Recurrent (LSTM) policies, played with one memory per environment.

The OpenAI agent zoo's Kick and Defend and Sumo agents are ``LSTMPolicy`` networks (Bansal et
al. 2018): an observation normalizer, then two towers (value and policy), each fully connected
ReLU layers, a basic LSTM cell and a linear output, and a state-independent log-std.
:class:`LSTMActorCritic` is that network in torch; :class:`RecurrentActor` plays it.

Memory and episodes. A recurrent policy's action depends on what it saw earlier in the episode,
so :class:`RecurrentActor` keeps one cell state per environment and must see every environment
of its seat at every step (like a mixture: ``per_episode``). The loops that play policies tell
it where episodes ended (:func:`~robustrl.policies.actor.episodes_ended`) and it zeroes those
environments' memory, as the zoo's ``policy.reset()`` does. Where a game is reset, the loops
call :func:`~robustrl.policies.actor.forget`, and every memory starts from zero; so does a call
with another number of environments than the last (a new game).

Training. PPO retrains a recurrent policy (a defense's victim) with its memory carried
through the rollout and whole sequences in the update (:mod:`robustrl.rl.recurrent`), and
detection reads its activations and critic step by step with its memory
(:class:`~robustrl.detection.features.RecurrentReader`); a whitebox attack's explainers and the
report's saliency read it at the memory it acted with (:mod:`robustrl.attacks.recurrent_victim`).
Distillation, the population defense's anchor and a competence reference read feed-forward
networks only; those say so. Its card's architecture carries ``"kind": "lstm"``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from robustrl.errors import PolicyLoadError
from robustrl.policies.actor import TorchActor
from robustrl.policies.actor_critic import ActionSpec, ActorCritic, Architecture, finite_number
from robustrl.policies.normalizer import RunningNorm

#: The ``kind`` of an LSTM policy's architecture on its card (feed-forward cards have none).
KIND = "lstm"

#: One tower's memory: (h, c), each (N, cell_size).
CellState = tuple[torch.Tensor, torch.Tensor]


@dataclass(frozen=True)
class LSTMArchitecture:
    """Everything needed to rebuild an :class:`LSTMActorCritic` before loading its weights.

    ``hidden_sizes`` lists the fully connected (ReLU) widths before the cell and, last, the
    cell's size: the zoo's ``hiddens`` ([128, 128]: one 128-wide layer, a 128-unit cell). The
    normalizer's std is ``sqrt(max(var, obs_var_floor) + obs_epsilon)``, clipped to
    ``±obs_clip`` (the zoo's: floor 1e-2, epsilon 0, clip 5).
    """

    obs_dim: int
    action: ActionSpec
    hidden_sizes: tuple[int, ...] = (128, 128)
    critic: bool = True
    obs_clip: float = 5.0
    obs_epsilon: float = 0.0
    obs_var_floor: float = 1e-2

    def __post_init__(self) -> None:
        if self.action.kind != "box":
            raise PolicyLoadError("an LSTM policy has Box actions (a Gaussian mean)")
        if not self.hidden_sizes or min(self.hidden_sizes) < 1:
            raise PolicyLoadError("an LSTM policy needs at least the cell's size in hidden_sizes")
        if not (self.obs_clip > 0 and self.obs_epsilon >= 0 and self.obs_var_floor >= 0):
            raise PolicyLoadError(
                "the observation normalizer needs obs_clip > 0 and obs_epsilon, obs_var_floor >= 0"
            )
        if self.obs_epsilon == 0 and self.obs_var_floor == 0:
            raise PolicyLoadError(
                "the observation normalizer needs obs_epsilon > 0 or obs_var_floor > 0 "
                "(a zero variance would divide by zero)"
            )

    @property
    def action_mask(self) -> None:
        """No legal-move mask: an LSTM policy has Box actions (as :class:`Architecture`'s)."""
        return None

    @property
    def cell_size(self) -> int:
        """The LSTM cell's size (the last of ``hidden_sizes``)."""
        return self.hidden_sizes[-1]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form for cards."""
        return {
            "kind": KIND,
            "obs_dim": self.obs_dim,
            "action": self.action.to_dict(),
            "hidden_sizes": list(self.hidden_sizes),
            "activation": "relu",
            "critic": self.critic,
            "obs_clip": self.obs_clip,
            "obs_epsilon": self.obs_epsilon,
            "obs_var_floor": self.obs_var_floor,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LSTMArchitecture:
        """Inverse of :meth:`to_dict`; PolicyLoadError when a field is missing or wrong."""
        try:
            if data.get("kind") != KIND:
                raise ValueError(f"kind is {data.get('kind')!r}, not {KIND!r}")
            if data.get("activation", "relu") != "relu":
                raise ValueError("an LSTM policy's layers before the cell are ReLU")
            numbers = {
                key: finite_number(data[key], key)
                for key in ("obs_clip", "obs_epsilon", "obs_var_floor")
            }
            return cls(
                obs_dim=int(data["obs_dim"]),
                action=ActionSpec.from_dict(data["action"]),
                hidden_sizes=tuple(int(h) for h in data["hidden_sizes"]),
                critic=bool(data.get("critic", True)),
                **numbers,
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise PolicyLoadError(
                f"the policy card's LSTM architecture is incomplete: {exc}"
            ) from exc


def is_recurrent(architecture: dict[str, Any]) -> bool:
    """Whether a card's architecture describes an LSTM policy."""
    return architecture.get("kind") == KIND


def architecture_from_card(data: dict[str, Any]) -> Architecture | LSTMArchitecture:
    """The architecture a card's ``architecture`` describes: an LSTM one where its ``kind``
    says ``lstm``, else a feed-forward one; PolicyLoadError when it is incomplete."""
    return LSTMArchitecture.from_dict(data) if is_recurrent(data) else Architecture.from_dict(data)


def build_network(arch: Architecture | LSTMArchitecture) -> ActorCritic | LSTMActorCritic:
    """The (untrained) network of an architecture, ready for its weights."""
    return LSTMActorCritic(arch) if isinstance(arch, LSTMArchitecture) else ActorCritic(arch)


def lstm_parameters(obs_dim: int, hidden: list[int], action: int, critic: bool) -> int:
    """Weights and biases of an LSTM actor (and its critic) of these widths, log-std included.

    torch's cell keeps two bias vectors (input and hidden), where TensorFlow's kept one.
    """

    def tower(out: int) -> int:
        width, total = obs_dim, 0
        for size in hidden[:-1]:
            total += width * size + size
            width = size
        cell = hidden[-1]
        return total + 4 * cell * (width + cell) + 8 * cell + cell * out + out

    return tower(action) + (tower(1) if critic else 0) + action


class Tower(nn.Module):
    """One tower of :class:`LSTMActorCritic`: ReLU layers, an LSTM cell and a linear output,
    one step at a time (the update unrolls it over sequences: :mod:`robustrl.rl.recurrent`)."""

    def __init__(self, width: int, hidden: tuple[int, ...], out: int) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        for size in hidden[:-1]:
            layers += [nn.Linear(width, size), nn.ReLU()]
            width = size
        self.pre = nn.Sequential(*layers)
        self.cell = nn.LSTMCell(width, hidden[-1])
        self.out = nn.Linear(hidden[-1], out)

    def forward(self, x: torch.Tensor, state: CellState) -> tuple[torch.Tensor, CellState]:
        """The output for normalized observations ``x`` (N, D) and the next memory."""
        h, c = self.cell(self.pre(x), state)
        return self.out(h), (h, c)


class LSTMActorCritic(nn.Module):
    """The zoo's ``LSTMPolicy``: a normalizer, then value and policy towers with their own cell.

    :meth:`step` advances both towers by one observation; :meth:`unroll` runs a whole episode.
    """

    def __init__(self, arch: LSTMArchitecture) -> None:
        super().__init__()
        self.arch = arch
        self.normalizer = RunningNorm(
            arch.obs_dim, arch.obs_clip, arch.obs_epsilon, arch.obs_var_floor
        )
        self.actor = Tower(arch.obs_dim, arch.hidden_sizes, arch.action.size)
        self.critic = Tower(arch.obs_dim, arch.hidden_sizes, 1) if arch.critic else None
        self.log_std = nn.Parameter(torch.zeros(arch.action.size))
        self.is_discrete = False

    def initial_state(self, n: int) -> CellState:
        """The memory of ``n`` environments at an episode's start: zeros."""
        size, dtype = self.arch.cell_size, self.log_std.dtype
        return torch.zeros(n, size, dtype=dtype), torch.zeros(n, size, dtype=dtype)

    def with_fresh_critic(self, seed: int = 0) -> LSTMActorCritic:
        """A copy of this policy with a newly initialized value tower (for critic-less ones)."""
        torch.manual_seed(seed)
        clone = LSTMActorCritic(LSTMArchitecture(**{**self.arch.__dict__, "critic": True}))
        state = {k: v for k, v in self.state_dict().items() if not k.startswith("critic.")}
        clone.load_state_dict(state, strict=False)
        return clone

    def policy_step(self, obs: torch.Tensor, state: CellState) -> tuple[torch.Tensor, CellState]:
        """The Gaussian mean for raw observations (N, obs_dim), and the policy tower's next
        memory (the hot path: the value tower is not run)."""
        return self.actor(self.normalizer.forward(obs), state)

    def step(
        self, obs: torch.Tensor, state: CellState, value_state: CellState
    ) -> tuple[torch.Tensor, torch.Tensor, CellState, CellState]:
        """The mean and the value (N,) for raw observations, and both towers' next memory."""
        if self.critic is None:
            raise RuntimeError("this policy has no critic")
        x = self.normalizer.forward(obs)
        mean, state = self.actor(x, state)
        value, value_state = self.critic(x, value_state)
        return mean, value.squeeze(-1), state, value_state

    def unroll(self, episode: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Means (T, N, act) and values (T, N) over observations (T, N, obs_dim) of episodes
        that start at step 0."""
        n = episode.shape[1]
        state, value_state = self.initial_state(n), self.initial_state(n)
        means, values = [], []
        for obs in episode:
            mean, value, state, value_state = self.step(obs, state, value_state)
            means.append(mean)
            values.append(value)
        return torch.stack(means), torch.stack(values)


#: A network PPO trains: feed-forward or recurrent.
Trainable = ActorCritic | LSTMActorCritic


def network_actor(model: Trainable) -> TorchActor | RecurrentActor:
    """The actor that plays a network: one memory per environment for a recurrent one."""
    if isinstance(model, LSTMActorCritic):
        return RecurrentActor(model)
    return TorchActor(model, model.is_discrete)


class RecurrentActor:
    """Plays an :class:`LSTMActorCritic`, one memory per environment (see the module doc).

    Sampling draws from torch's global generator, as feed-forward actors do, so a seeded run
    samples the same actions.
    """

    #: Keeps per-episode state: it must see whole batches, and be told where episodes end.
    per_episode = True

    def __init__(self, module: LSTMActorCritic) -> None:
        self.module = module.eval()
        self.state: CellState | None = None

    @torch.inference_mode()
    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Every environment's action, advancing its memory by one step."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        if self.state is None or self.state[0].shape[0] != x.shape[0]:
            self.state = self.module.initial_state(x.shape[0])  # a new game
        mean, self.state = self.module.policy_step(x, self.state)
        if deterministic:
            return mean.numpy()
        scale = self.module.log_std.exp().expand_as(mean)
        return torch.normal(mean, scale).numpy()

    def forget(self) -> None:
        """The game was reset: every environment's memory starts from zero."""
        self.state = None

    def save_memory(self) -> CellState | None:
        """A copy of every environment's memory (:func:`~robustrl.policies.actor.own_memory`)."""
        return None if self.state is None else (self.state[0].clone(), self.state[1].clone())

    def restore_memory(self, memory: CellState | None) -> None:
        """Give back a memory :meth:`save_memory` took."""
        self.state = memory

    @torch.inference_mode()
    def episodes_ended(self, done: np.ndarray) -> None:
        """Zero the memory of the environments whose episode just ended."""
        if self.state is None:
            return
        ended = torch.as_tensor(np.asarray(done, dtype=bool))
        if ended.shape[0] != self.state[0].shape[0]:
            raise ValueError(
                f"episodes_ended: {ended.shape[0]} flags for {self.state[0].shape[0]} environments"
            )
        if bool(ended.any()):
            for tensor in self.state:
                tensor[ended] = 0.0
