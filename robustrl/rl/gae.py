"""Generalized advantage estimation (Schulman et al. 2016), truncated episodes bootstrapped.

Schulman et al. 2016, "High-Dimensional Continuous Control Using Generalized Advantage
Estimation"; a time limit is not a terminal state and is bootstrapped from the value of the
last observation (Pardo et al. 2018, "Time Limits in Reinforcement Learning").
"""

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
    """GAE(lambda) advantages and lambda-returns for a rollout of shape (T, N).

    At step t the one-step target is ``r_t`` when the episode terminated there, ``r_t + gamma *
    V(final_obs_t)`` when it was truncated (the game went on; we bootstrap from its true last
    observation, not from the next episode's first one), and ``r_t + gamma * V_{t+1}`` otherwise,
    where ``V_T`` is ``last_values``; ``delta_t`` is that target minus ``V_t``. The advantage is
    ``A_t = delta_t + gamma * lambda * A_{t+1}``, and the recursion stops at every episode end.
    An episode both terminated and truncated at a step counts as terminated (no bootstrap).
    CleanRL treats truncation as termination; that biases values near time limits.

    :param rewards: r_t, float (T, N).
    :param values: V(s_t) of the policy that played, (T, N).
    :param terminated: episode ended in a terminal state at step t, bool (T, N).
    :param truncated: episode cut by the time limit at step t, bool (T, N).
    :param final_values: V of the true last observation where ``truncated``, 0 elsewhere.
    :param last_values: V of the observation after the rollout's last step, (N,).
    :param gamma: the discount factor.
    :param gae_lambda: lambda of GAE(lambda): 0 gives the one-step TD errors, 1 the discounted
        returns (bootstrapped where the rollout or an episode is cut) minus the values.
    :return: ``(advantages, returns)``, both (T, N), with ``returns = advantages + values`` (the
        critic's regression target).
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


def compute_turn_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    terminated: torch.Tensor,
    truncated: torch.Tensor,
    final_values: torch.Tensor,
    last_values: torch.Tensor,
    acting: torch.Tensor,
    gamma: float,
    gae_lambda: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """GAE(lambda) over the learner's own moves of a turn-based rollout of shape (T, N).

    The rollout holds every ply; ``acting[t]`` marks the plies where the learner moved. Its
    transitions run from one of its moves to its next one in the same environment: the reward of
    a move is the sum of the learner's rewards from that ply up to its next move (so the -1 of a
    game the opponent won at its own ply is the reward of the learner's last move), discounted
    once per move of the learner (the opponent's plies are not time steps of the learner), and
    bootstrapped from V at the next move, from ``final_values`` where the episode was truncated
    in between, and from nothing where it terminated. Rewards that reach the learner before its
    first move of an episode belong to no move and are dropped. At the end of the rollout the
    bootstrap is ``last_values``, V of the observation after the last ply (a state where the
    opponent may be to move: the one approximation, on one move per environment and rollout).

    With every entry of ``acting`` true this is :func:`compute_gae` (up to the sign of zero).

    :param acting: bool (T, N), the plies where the learner moved; the other arguments as for
        :func:`compute_gae`.
    :return: ``(advantages, returns)``, both (T, N); both are 0 and V where the learner did not
        move (those rows take no part in the update).
    """
    steps = rewards.shape[0]
    advantages = torch.zeros_like(rewards)
    terminated = terminated.to(torch.bool)
    done = terminated | truncated.to(torch.bool)
    acting = acting.to(torch.bool)
    # A truncated (not terminated) episode bootstraps from its true last observation.
    end_bootstrap = torch.where(terminated, torch.zeros_like(final_values), final_values)
    zero = torch.zeros_like(last_values)
    # What the learner's most recent move before ply t+1 receives from the plies after it:
    # their rewards, the value it bootstraps from, and the advantage of its next move.
    carry_reward, carry_bootstrap, carry_advantage = zero, last_values, zero
    for t in reversed(range(steps)):
        ended = done[t]
        # An episode end at ply t: nothing after it belongs to a move at or before it.
        reward = torch.where(ended, rewards[t], rewards[t] + carry_reward)
        bootstrap = torch.where(ended, end_bootstrap[t], carry_bootstrap)
        following = torch.where(ended, zero, carry_advantage)
        delta = reward + gamma * bootstrap - values[t]
        advantage = delta + gamma * gae_lambda * following
        moved = acting[t]
        advantages[t] = torch.where(moved, advantage, zero)
        carry_reward = torch.where(moved, zero, reward)
        carry_bootstrap = torch.where(moved, values[t], bootstrap)
        carry_advantage = torch.where(moved, advantage, following)
    return advantages, torch.where(acting, advantages + values, values)
