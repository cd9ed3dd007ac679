"""The PPO loss terms (Schulman et al. 2017), as small functions that tests can check."""

from __future__ import annotations

import torch


def clipped_surrogate(advantages: torch.Tensor, ratio: torch.Tensor, clip: float) -> torch.Tensor:
    """PPO's policy loss: ``-E[min(r A, clip(r, 1-eps, 1+eps) A)]`` (to minimize)."""
    unclipped = -advantages * ratio
    clipped = -advantages * torch.clamp(ratio, 1.0 - clip, 1.0 + clip)
    return torch.max(unclipped, clipped).mean()


def value_loss(
    new_values: torch.Tensor,
    old_values: torch.Tensor,
    returns: torch.Tensor,
    clip: float | None,
) -> torch.Tensor:
    """Half squared error of the values; with ``clip``, the pessimum of clipped and unclipped."""
    unclipped = (new_values - returns).square()
    if clip is None:
        return 0.5 * unclipped.mean()
    clipped_values = old_values + torch.clamp(new_values - old_values, -clip, clip)
    return 0.5 * torch.max(unclipped, (clipped_values - returns).square()).mean()


def normalize(advantages: torch.Tensor) -> torch.Tensor:
    """Zero-mean, unit-variance advantages (a minibatch of one is left as it is)."""
    if advantages.numel() < 2:
        return advantages
    return (advantages - advantages.mean()) / (advantages.std() + 1e-8)
