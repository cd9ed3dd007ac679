"""Policy distillation of a mixture (method psro, ship: distilled)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium import spaces

from robustrl.defenses.distill import _Data, _kl, collect, distill_mixture
from robustrl.games import make
from robustrl.games.scripted import scripted_player
from robustrl.policies.actor import ScriptedActor
from robustrl.policies.actor_critic import ActionSpec, ActorCritic, Architecture
from robustrl.policies.io import load_policy
from robustrl.rl.opponents import OpponentPool, PoolMember
from robustrl.specs import DefenseSpec, GameSpec, PolicyRef


def _pong_networks() -> list[ActorCritic]:
    with make(GameSpec(id="pong"), num_envs=1) as probe:
        out = []
        for ref in ("zoo:pong/victim", "zoo:pong/regular-1"):
            module = load_policy(PolicyRef(ref=ref), probe, 1).module
            assert module is not None
            out.append(module)
    return out


def _random_pool(num_envs: int) -> OpponentPool:
    with make(GameSpec(id="pong"), num_envs=1) as probe:
        player = scripted_player("random", probe, 0, seed=3)
    return OpponentPool([PoolMember("random", ScriptedActor(player))], num_envs, seed=3)


def test_the_gaussian_kl_is_the_closed_form_torch_computes():
    arch = Architecture(obs_dim=3, action=_box(2), hidden_sizes=(8,))
    student = ActorCritic(arch)
    with torch.no_grad():
        student.log_std.copy_(torch.tensor([0.3, -0.2]))
    obs = torch.randn(5, 3)
    head = torch.randn(5, 2)
    log_std = torch.randn(5, 2) * 0.3
    data = _Data(obs=obs, head=head, log_std=log_std)
    mine = _kl(student, data, torch.arange(5))
    out = student.head(obs)
    want = torch.distributions.kl_divergence(
        torch.distributions.Normal(head, log_std.exp()),
        torch.distributions.Normal(out, student.log_std.exp().expand_as(out)),
    ).sum(-1)
    assert torch.allclose(mine, want, atol=1e-5)


def _box(size: int) -> ActionSpec:
    return ActionSpec.from_space(spaces.Box(-1.0, 1.0, (size,), dtype=np.float32))


def test_a_one_member_mixture_is_its_member_and_a_fit_closes_the_gap():
    victim, regular = _pong_networks()
    with make(GameSpec(id="pong"), num_envs=4, seed=0) as game:
        _, result = distill_mixture(
            [victim, regular], [1.0, 0.0], game, 1, _random_pool(4), 256, 1, seed=0,
            deterministic=True,
        )  # fmt: skip
    # The heaviest member's copy already is the mixture: nothing to learn.
    assert result.kl_before == pytest.approx(0.0, abs=1e-6)
    assert result.samples == 256 and result.agreement == 1.0
    with make(GameSpec(id="pong"), num_envs=4, seed=0) as game:
        student, mixed = distill_mixture(
            [victim, regular], [0.4, 0.6], game, 1, _random_pool(4), 1024, 15, seed=0,
            deterministic=True,
        )  # fmt: skip
    assert mixed.kl_before > 0.05
    assert mixed.kl_after < 0.5 * mixed.kl_before
    # The members themselves are left as they were; the student is a new network.
    assert student is not regular and student is not victim
    assert not torch.equal(student.actor[0].weight, regular.actor[0].weight)


def test_play_records_the_playing_members_distribution_and_is_seeded():
    victim, regular = _pong_networks()
    runs = []
    for _ in range(2):
        with make(GameSpec(id="pong"), num_envs=3, seed=1) as game:
            runs.append(collect(game, 1, [victim, regular], [0.5, 0.5], _random_pool(3), 90, 5,
                                deterministic=False))  # fmt: skip
    a, b = runs
    assert len(a.obs) == 90 and torch.equal(a.obs, b.obs) and torch.equal(a.head, b.head)
    with torch.no_grad():
        own = [torch.allclose(a.head[i], m.head(a.obs[i : i + 1])[0]) for m in (victim, regular)
               for i in range(90)]  # fmt: skip
    # Every sample's head is one member's output at its observation.
    per_member = np.array(own).reshape(2, 90)
    assert per_member.any(axis=0).all()


def test_ship_distilled_is_psro_only_and_neutral_in_keys():
    assert "ship" not in DefenseSpec(method="psro").key_fields()
    assert DefenseSpec(method="psro", ship="distilled").key_fields()["ship"] == "distilled"
    with pytest.raises(ValueError, match="only method psro"):
        DefenseSpec(method="population", ship="distilled")
