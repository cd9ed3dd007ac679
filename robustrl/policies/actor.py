"""The one interface every policy offers to games and evaluations: batched ``act``."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import torch

from robustrl.games.scripted import ScriptedPlayer
from robustrl.policies.actor_critic import ActorCritic


@runtime_checkable
class Actor(Protocol):
    """Maps a batch of observations (N, obs_dim) to a batch of actions."""

    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Actions for a batch of observations."""
        ...


class TorchActor:
    """An Actor over a torch module: an :class:`ActorCritic` or a TorchScript function.

    ``module`` is kept for whitebox use only; black-box attackers receive ``act`` alone.
    """

    def __init__(self, module: torch.nn.Module, discrete: bool = False) -> None:
        self.module = module.eval()
        self.discrete = discrete

    @torch.inference_mode()
    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Actions (float32, or int64 for discrete policies)."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        if isinstance(self.module, ActorCritic):
            action, _ = self.module.sample(x, deterministic=deterministic)
        else:
            action = self.module(x)
        out = action.numpy()
        return out.astype(np.int64) if self.discrete else out.astype(np.float32)


class ScriptedActor:
    """An Actor over a scripted player; ``deterministic`` does not change what it does."""

    def __init__(self, player: ScriptedPlayer) -> None:
        self.player = player

    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """The scripted player's actions."""
        return self.player.act(obs)
