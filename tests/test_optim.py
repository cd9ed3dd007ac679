"""FlatAdam computes what torch.optim.Adam after clip_grad_norm_ computes, bit for bit."""

from __future__ import annotations

import torch

from robustrl.games import make
from robustrl.policies.actor_critic import ActorCritic, architecture_for
from robustrl.rl.optim import FlatAdam
from robustrl.specs import PPOConfig


def _policy(seed: int = 0) -> ActorCritic:
    torch.manual_seed(seed)
    game = make("pong", num_envs=1)
    return ActorCritic(architecture_for(game.observation_spaces[0], game.action_spaces[0],
                                        PPOConfig()))  # fmt: skip


def _loss(policy: ActorCritic, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    logp, entropy, value = policy.evaluate(obs, actions)
    return -(logp.mean()) + 0.5 * value.square().mean() - 0.01 * entropy.mean()


def test_flat_adam_equals_torch_adam_with_clipping_bit_for_bit():
    reference, flat = _policy(), _policy()
    torch_adam = torch.optim.Adam(reference.parameters(), lr=1e-3, eps=1e-5, foreach=True)
    ours = FlatAdam(flat.parameters(), lr=1e-3, eps=1e-5)
    generator = torch.Generator().manual_seed(1)
    for step in range(60):
        obs = torch.randn(256, 13, generator=generator) * 3
        actions = torch.randn(256, 2, generator=generator)
        lr = 1e-3 * (1 - step / 60)  # annealed, as PPO does
        for group in torch_adam.param_groups:
            group["lr"] = lr
        ours.param_groups[0]["lr"] = lr
        torch_adam.zero_grad(set_to_none=True)
        _loss(reference, obs, actions).backward()
        torch.nn.utils.clip_grad_norm_(reference.parameters(), 0.5)
        torch_adam.step()
        ours.zero_grad()
        _loss(flat, obs, actions).backward()
        assert all(p.grad.data_ptr() >= ours.grad.data_ptr() for p in flat.parameters())
        ours.clip_grad_norm_(0.5)
        ours.step()
    for (name, a), b in zip(reference.named_parameters(), flat.parameters(), strict=True):
        assert torch.equal(a, b), name


def test_a_subset_of_parameters_and_the_state_round_trip():
    policy = _policy()
    critic = [p for n, p in policy.named_parameters() if n.startswith("critic.")]
    actor_before = policy.actor[0].weight.clone()
    ours = FlatAdam(critic, lr=1e-2)
    obs = torch.randn(64, 13)
    for _ in range(3):
        ours.zero_grad()
        policy.value(obs).square().mean().backward()
        ours.step()
    assert torch.equal(policy.actor[0].weight, actor_before)  # not in the optimizer
    state = ours.state_dict()
    # The state has torch's format: torch's Adam loads it, and ours loads torch's.
    torch_adam = torch.optim.Adam([torch.nn.Parameter(p.detach().clone()) for p in critic])
    torch_adam.load_state_dict(state)
    again = FlatAdam(critic, lr=1.0)
    again.load_state_dict(torch_adam.state_dict())
    assert again.steps == 3 and again.param_groups[0]["lr"] == 1e-2
    assert torch.equal(again.exp_avg, ours.exp_avg)
    assert torch.equal(again.exp_avg_sq, ours.exp_avg_sq)


def test_the_normal_quantiles_are_scipys():
    from scipy.stats import norm

    from robustrl.evaluation.stats import _NORMAL_QUANTILES, normal_quantile

    for confidence, z in _NORMAL_QUANTILES.items():
        assert z == float(norm.ppf(0.5 + confidence / 2.0))
    assert normal_quantile(0.97) == float(norm.ppf(0.5 + 0.97 / 2.0))
