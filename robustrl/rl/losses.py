"""The PPO loss terms (Schulman et al. 2017), as small functions that tests can check.

Value clipping is not in the paper: it comes from OpenAI Baselines' ``ppo2`` (see Engstrom et
al. 2020, "Implementation Matters in Deep Policy Gradients"), as does per-minibatch advantage
normalization.
"""

from __future__ import annotations

import torch


def clipped_surrogate(advantages: torch.Tensor, ratio: torch.Tensor, clip: float) -> torch.Tensor:
    """PPO's policy loss ``-L^CLIP = -E[min(r A, clip(r, 1-eps, 1+eps) A)]`` (Eq. 7; to minimize).

    :param advantages: A_t of the minibatch.
    :param ratio: r_t(theta), the new policy's probability of a_t over the old one's.
    :param clip: eps, the clipping range (``clip_coef``).
    """
    unclipped = -advantages * ratio
    clipped = -advantages * torch.clamp(ratio, 1.0 - clip, 1.0 + clip)
    return torch.max(unclipped, clipped).mean()


def value_loss(
    new_values: torch.Tensor,
    old_values: torch.Tensor,
    returns: torch.Tensor,
    clip: float | None,
) -> torch.Tensor:
    """Half squared error of the values; with ``clip``, the pessimum of clipped and unclipped.

    :param new_values: V(s_t) of the current critic.
    :param old_values: V(s_t) recorded in the rollout.
    :param returns: the targets (GAE(lambda) returns).
    :param clip: None for the plain loss; else the range the new values are clipped to around
        the old ones (``clip_coef`` when ``clip_vloss``).
    """
    unclipped = (new_values - returns).square()
    if clip is None:
        return 0.5 * unclipped.mean()
    clipped_values = old_values + torch.clamp(new_values - old_values, -clip, clip)
    return 0.5 * torch.max(unclipped, (clipped_values - returns).square()).mean()


def normalize(advantages: torch.Tensor) -> torch.Tensor:
    """Zero-mean, unit-variance advantages (a minibatch of one is left as it is).

    The standard deviation is the unbiased one, plus 1e-8 against division by zero.
    """
    if advantages.numel() < 2:
        return advantages
    return (advantages - advantages.mean()) / (advantages.std() + 1e-8)
