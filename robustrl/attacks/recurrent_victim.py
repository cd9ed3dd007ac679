"""A recurrent (LSTM) victim's network read by whitebox code: its memory, and its policy as a
function of the observation alone at a given memory.

An LSTM victim's action at step t depends on its observation o(t) and on its memory m(t), what
it kept of the episode's earlier steps. The gradient explainers of the guided attack (Eq. 14)
and the report's saliency ask how the action depends on the observation, so they take the
gradient at a fixed memory: d mu(o(t); m(t)) / d o(t). m(t) does not depend on o(t), so this is
also the exact gradient of the unrolled network's step-t output with respect to o(t).

:class:`PolicyMemory` follows the victim's policy-tower memory from the observations it acted
on and the episode ends, as :class:`~robustrl.policies.recurrent.RecurrentActor` keeps it while
it plays; :class:`AtMemory` is the network the explainers differentiate.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from robustrl.policies.recurrent import CellState, LSTMActorCritic, RecurrentActor


def stacked(state: CellState) -> Tensor:
    """A policy-tower memory (h, c) as one (N, 2 * cell) tensor, the form buffers store."""
    return torch.cat(state, dim=1)


class PolicyMemory:
    """The victim's policy-tower memory in every environment, advanced step by step.

    It is a :class:`~robustrl.policies.recurrent.RecurrentActor` of the victim's network, played
    on the observations the victim acted on, so the memory moves and is zeroed exactly as the
    victim's own does. :meth:`step` takes a step's observations and episode ends and returns
    the memory the victim acted with (zeros where an episode starts); :meth:`forget` is for a
    game reset (every memory starts from zero).
    """

    def __init__(self, module: LSTMActorCritic) -> None:
        self.module = module
        self._actor = RecurrentActor(module)

    def forget(self) -> None:
        """The game was reset: every environment's memory starts from zero."""
        self._actor.forget()

    def step(self, obs: np.ndarray | Tensor, done: np.ndarray) -> Tensor:
        """The (N, 2 * cell) memory the victim acted with on ``obs`` (N, obs_dim); advances."""
        x = np.asarray(obs, dtype=np.float32)
        state = self._actor.state
        if state is None or state[0].shape[0] != len(x):
            state = self.module.initial_state(len(x))  # what the actor starts from, too
        before = stacked(state).clone()
        self._actor.act(x)
        self._actor.episodes_ended(np.asarray(done, dtype=bool))
        return before


def episode_memory(module: LSTMActorCritic, observations: Tensor) -> Tensor:
    """The memory (T, 2 * cell) of each step of one episode that starts at step 0, (T, obs)."""
    memory = PolicyMemory(module)
    not_done = np.zeros(1, dtype=bool)
    return torch.cat([memory.step(obs.unsqueeze(0), not_done) for obs in observations])


class AtMemory:
    """The victim's mean action as a function of its raw observation, at fixed memories.

    ``memory`` (B, 2 * cell) holds one memory per row of a batch of B observations. The
    explainers stack copies of such a batch (integrated gradients its path points step-major,
    SmoothGrad its noisy copies sample-major): a call with k * B rows gives row r the memory
    ``r mod B``, so each copy of observation b is read at b's memory. Rows are independent, as
    the explainers require.
    """

    def __init__(self, module: LSTMActorCritic, memory: Tensor) -> None:
        self.module = module
        self.memory = memory.detach()

    def __call__(self, obs: Tensor) -> Tensor:
        rows = len(self.memory)
        copies, rest = divmod(len(obs), rows) if rows else (0, len(obs))
        if rest or (rows == 0 and len(obs)):
            raise ValueError(f"{len(obs)} observations for {rows} memories (a multiple is needed)")
        memory = self.memory.repeat(copies, 1) if copies > 1 else self.memory
        h, c = memory.to(obs.dtype).split(self.module.arch.cell_size, dim=1)
        mean, _ = self.module.policy_step(obs, (h.contiguous(), c.contiguous()))
        return mean
