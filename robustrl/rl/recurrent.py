"""PPO's side of a recurrent (LSTM) learner: memory through the rollout, sequences in the update.

A feed-forward learner's samples are single steps. A recurrent policy's action depends on its
memory, so :class:`~robustrl.rl.ppo.PPOTrainer` trains an
:class:`~robustrl.policies.recurrent.LSTMActorCritic` this way (truncated backpropagation
through time over the rollout, as sb3-contrib's ``RecurrentPPO`` does):

- The rollout carries one memory per environment for each tower (:class:`RolloutMemory`),
  zeroed where an episode ends, as :class:`~robustrl.policies.recurrent.RecurrentActor` plays
  the policy; the memory at the rollout's start is kept.
- The update's minibatches are sets of whole environments (all T steps of each), and the
  towers are unrolled again from the kept memory, zeroed at the same steps
  (:func:`evaluate_sequences`). Before the first gradient step the log-probabilities and values
  equal the rollout's.

The memory does not enter checkpoints: the trainer resets the game at every checkpoint
boundary, and every memory starts from zero there (:meth:`RolloutMemory.forget`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torch.func import functional_call

from robustrl.policies.recurrent import CellState, LSTMActorCritic, Tower

_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)

#: The batch key of a minibatch's starting memory: (4, n, cell), the actor's h and c, then
#: the critic's.
MEMORY = "memory"
#: The batch key of where episodes ended: (T * n,) bool, step-major like every other field.
EPISODE_ENDS = "episode_ends"


@dataclass
class Memory:
    """Both towers' memory for ``n`` environments. Never changed in place: each step makes a
    new one, so a memory kept for the update stays as it was."""

    actor: CellState
    critic: CellState

    @classmethod
    def zeros(cls, module: LSTMActorCritic, n: int) -> Memory:
        """Every environment at an episode's start."""
        return cls(module.initial_state(n), module.initial_state(n))

    def stacked(self) -> torch.Tensor:
        """(4, n, cell): the form a minibatch carries (:data:`MEMORY`)."""
        return torch.stack([*self.actor, *self.critic])

    @classmethod
    def unstack(cls, tensor: torch.Tensor) -> Memory:
        """The inverse of :meth:`stacked`."""
        return cls((tensor[0], tensor[1]), (tensor[2], tensor[3]))

    def kept(self, keep: torch.Tensor) -> Memory:
        """This memory times ``keep`` (n, 1): 0 zeroes an environment's, 1 keeps it."""
        (h, c), (hv, cv) = self.actor, self.critic
        return Memory((h * keep, c * keep), (hv * keep, cv * keep))


class RolloutMemory:
    """The learner's memory during rollouts, one per environment.

    :meth:`act` advances it; :meth:`value` reads the critic without advancing it (the bootstrap
    of a truncated episode's true last observation, and of the observation after the rollout);
    :meth:`ended` zeroes the environments whose episode ended.
    """

    def __init__(self, module: LSTMActorCritic, num_envs: int) -> None:
        self.module, self.num_envs = module, num_envs
        self.memory = Memory.zeros(module, num_envs)
        #: The memory at the current rollout's start (:meth:`begin`), for the update.
        self.start = self.memory

    def forget(self) -> None:
        """The game was reset: every memory starts from zero."""
        self.memory = Memory.zeros(self.module, self.num_envs)

    def begin(self) -> None:
        """A rollout starts: keep its first memory for the update."""
        self.start = self.memory

    def act(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sampled actions, their log-probabilities and the values; advances the memory."""
        mean, value, actor, critic = self.module.step(obs, self.memory.actor, self.memory.critic)
        self.memory = Memory(actor, critic)
        scale = self.module.log_std.exp().expand_as(mean)
        action = torch.normal(mean, scale)
        return action, gaussian_log_prob(action, mean, self.module.log_std), value

    def value(self, obs: torch.Tensor, rows: np.ndarray | None = None) -> torch.Tensor:
        """V of ``obs`` (those of environments ``rows``, or all), from the critic's memory as
        it is now; the memory is not advanced."""
        module = self.module
        if module.critic is None:
            raise RuntimeError("this policy has no critic")
        h, c = self.memory.critic
        if rows is not None:
            index = torch.as_tensor(rows, dtype=torch.long)
            h, c = h[index], c[index]
        out, _ = module.critic(module.normalizer.forward(obs), (h, c))
        return out.squeeze(-1)

    def ended(self, done: np.ndarray) -> None:
        """Zero the memory of the environments whose episode just ended."""
        if not done.any():
            return
        keep = torch.as_tensor(~np.asarray(done, dtype=bool)).unsqueeze(-1)
        self.memory = self.memory.kept(keep)


def gaussian_log_prob(
    action: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor
) -> torch.Tensor:
    """log N(action; mean, exp(log_std)), summed over the action's dimensions."""
    log_std = log_std.expand_as(mean)
    z = (action - mean) * torch.exp(-log_std)
    return (-0.5 * z.square() - log_std - _HALF_LOG_2PI).sum(-1)


def evaluate_sequences(
    module: LSTMActorCritic,
    obs: torch.Tensor,
    actions: torch.Tensor,
    episode_ends: torch.Tensor,
    start: Memory,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Log-probabilities, entropies, values and means of stored actions along whole rollouts.

    :param obs: (T * n, obs_dim), step-major: the n environments of step 0, then of step 1...
    :param actions: (T * n, act), in the same order.
    :param episode_ends: (T * n,) bool: the episode ended at this step (the memory is zeroed
        before the next one).
    :param start: the memory of the n environments at the rollout's start.
    :return: each (T * n, ...), in the same order.
    """
    n = start.actor[0].shape[0]
    steps = obs.shape[0] // n
    x = module.normalizer.forward(obs).reshape(steps, n, -1)
    ends = episode_ends.reshape(steps, n)
    if module.critic is None:
        raise RuntimeError("this policy has no critic")
    out = _unroll(module.actor, x, start.actor, ends).reshape(steps * n, -1)
    values = _unroll(module.critic, x, start.critic, ends).reshape(-1)
    logp = gaussian_log_prob(actions, out, module.log_std)
    entropy = (module.log_std.expand_as(out) + 0.5 + _HALF_LOG_2PI).sum(-1)
    return logp, entropy, values, out


def _unroll(tower: Tower, x: torch.Tensor, state: CellState, ends: torch.Tensor) -> torch.Tensor:
    """One tower's outputs (T, n, out) along (T, n, D) normalized observations.

    The layers before and after the cell run on all steps at once. The cell runs as torch's
    fused sequence LSTM (with the cell's own weights) over the stretches between the steps
    where some environment's episode ended, and those environments' memory is zeroed between
    stretches: the cell's arithmetic, at a fraction of a step-by-step loop's cost (its weight
    gradients are one product over the stretch, not one per step).
    """
    inputs = tower.pre(x)
    cell = tower.cell
    sequence = _sequence_lstm(cell.input_size, cell.hidden_size)
    weights = {
        "weight_ih_l0": cell.weight_ih,
        "weight_hh_l0": cell.weight_hh,
        "bias_ih_l0": cell.bias_ih,
        "bias_hh_l0": cell.bias_hh,
    }
    stops = ends.any(1).nonzero().squeeze(1).tolist()
    last = x.shape[0] - 1
    if not stops or stops[-1] != last:
        stops.append(last)
    h, c = state[0].unsqueeze(0), state[1].unsqueeze(0)
    outputs, begin = [], 0
    for stop in stops:
        out, (h, c) = functional_call(sequence, weights, (inputs[begin : stop + 1], (h, c)))
        outputs.append(out)
        keep = (~ends[stop]).to(h.dtype)[None, :, None]
        h, c = h * keep, c * keep
        begin = stop + 1
    return tower.out(torch.cat(outputs))


@functools.cache
def _sequence_lstm(input_size: int, hidden_size: int) -> nn.LSTM:
    """A one-layer sequence LSTM of these sizes, called with a cell's weights in place of its
    own (:func:`torch.func.functional_call`). Built without drawing from torch's generator:
    where a process builds it first must not change what a seeded run draws (a resumed run
    builds it later than an uninterrupted one)."""
    with torch.random.fork_rng(devices=[]):
        return nn.LSTM(input_size, hidden_size)
