"""Generalized advantage estimation (Schulman et al. 2016) with correct truncation handling."""

from __future__ import annotations

import torch


def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    terminated: torch.Tensor,
    truncated: torch.Tensor,
    final_values: torch.Tensor,
    last_values: torch.Tensor,
    gamma: float,
    gae_lambda: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages and returns for a rollout of shape (T, N).

    At step t the one-step target is ``r_t`` when the episode terminated there, ``r_t + gamma *
    V(final_obs_t)`` when it was truncated (the game went on; we bootstrap from its true last
    observation, not from the next episode's first one), and ``r_t + gamma * V_{t+1}`` otherwise,
    where ``V_T`` is ``last_values``. The advantage recursion stops at every episode end.
    CleanRL treats truncation as termination; that biases values near time limits.
    """
    steps = rewards.shape[0]
    advantages = torch.zeros_like(rewards)
    running = torch.zeros_like(last_values)
    terminated = terminated.to(rewards.dtype)
    # An episode that both terminated and hit the time limit terminated: no bootstrap.
    truncated = truncated.to(rewards.dtype) * (1.0 - terminated)
    done = torch.clamp(terminated + truncated, max=1.0)
    for t in reversed(range(steps)):
        next_values = last_values if t == steps - 1 else values[t + 1]
        bootstrap = (1.0 - done[t]) * next_values + truncated[t] * final_values[t]
        delta = rewards[t] + gamma * bootstrap - values[t]
        running = delta + gamma * gae_lambda * (1.0 - done[t]) * running
        advantages[t] = running
    return advantages, advantages + values
