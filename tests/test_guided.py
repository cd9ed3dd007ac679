"""The guided attack: black-box contract, valid-transition masking, explainers, whitebox switch."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from robustrl.attacks.guided import GuidedTerm, deviation
from robustrl.attacks.training import train_adversary
from robustrl.attacks.victim import load_victim
from robustrl.games import make
from robustrl.policies.actor_critic import ActorCritic, architecture_for
from robustrl.rl.opponents import OpponentPool, PoolMember
from robustrl.rl.ppo import PPOTrainer
from robustrl.specio import parse_spec
from robustrl.specs import EvalSpec, GuidedAttackSpec, PPOConfig, VictimSpec

SMALL = PPOConfig(num_envs=16, num_steps=32, num_minibatches=2, update_epochs=1)
EVAL = EvalSpec(episodes=8, bootstrap_samples=100)


def _attack(**kw) -> GuidedAttackSpec:
    return GuidedAttackSpec(
        timesteps=16 * 32 * 2, ppo=SMALL, eval_every=10**9, eval_episodes=4, **kw
    )


def _trainer(victim_file: Path, attack: GuidedAttackSpec):
    game = make("pong", num_envs=16, seed=0)
    handle = load_victim(
        VictimSpec(game="pong", policy=str(victim_file)), game, whitebox=attack.whitebox
    )
    policy = ActorCritic(architecture_for(game.observation_spaces[0], game.action_spaces[0], SMALL))
    pool = OpponentPool([PoolMember("victim", handle, deterministic=True)], 16)
    guided = GuidedTerm(attack, handle.target, game, seed=0)
    trainer = PPOTrainer(game, 0, policy, pool, SMALL, attack.timesteps, 0, extensions=[guided])
    return trainer, guided, handle


def test_black_box_attack_never_touches_the_victims_parameters(victim_file: Path):
    game = make("pong", num_envs=16, seed=0)
    victim_model = load_victim(
        VictimSpec(game="pong", policy=str(victim_file)), game, whitebox=True
    ).network
    trainer, guided, handle = _trainer(victim_file, _attack())
    # The network inside the black-box handle: watch every parameter for a gradient.
    hidden = handle._act.__self__.actor.module  # the test may look inside; the attack may not
    before = {k: v.clone() for k, v in hidden.state_dict().items()}
    grads = []
    for param in hidden.parameters():
        param.register_hook(lambda g: grads.append(g))
    calls = []
    original = hidden.head
    hidden.head = lambda *a, **k: (calls.append(torch.is_grad_enabled()), original(*a, **k))[1]
    result = trainer.train()
    assert result.iterations == 2
    assert calls and not any(calls), "the victim is called, never with gradients"
    assert grads == [] and all(p.grad is None for p in hidden.parameters())
    for key, value in hidden.state_dict().items():
        torch.testing.assert_close(value, before[key])
    assert not handle.whitebox and guided.surrogates.policy is not None
    torch.testing.assert_close(
        victim_model.state_dict()["actor.0.weight"], before["actor.0.weight"]
    )


def test_guided_metrics_are_logged(victim_file: Path):
    trainer, _, _ = _trainer(victim_file, _attack())
    metrics = trainer.train().last_metrics
    for key in (
        "guided/L_ad",
        "guided/action_deviation",
        "guided/obs_deviation",
        "lambda_mean",
        "lambda_std",
        "f_holdout_mae",
        "h_holdout_mae",
        "h_valid_fraction",
    ):
        assert key in metrics, key
    assert 0.0 <= metrics["lambda_min"] <= metrics["lambda_max"] <= 1.0


def test_invalid_transitions_do_not_enter_the_guided_term(victim_file: Path):
    trainer, guided, _ = _trainer(victim_file, _attack())
    trainer._restart_streams()
    trainer.collect()
    guided.on_rollout_end(trainer)
    fields = trainer.buffer.fields
    assert not fields["valid_next"][-1].any()  # the rollout's last step has no t+1
    done = fields["terminated"] | fields["truncated"]
    assert not (fields["valid_next"] & done).any()
    batch = {name: trainer.buffer.flat(name).clone() for name in fields}
    term, _ = guided.loss(trainer, batch)
    invalid = ~batch["valid_next"]
    batch["v_next_obs"][invalid] = 1e6  # garbage where t+1 is not defined
    batch["v_next_act"][invalid] = -1e6
    term2, _ = guided.loss(trainer, batch)
    assert float(term.detach()) == pytest.approx(float(term2.detach()))


def test_the_term_only_trains_the_adversary(victim_file: Path):
    trainer, guided, _ = _trainer(victim_file, _attack())
    trainer._restart_streams()
    trainer.collect()
    guided.on_rollout_end(trainer)
    batch = {name: trainer.buffer.flat(name) for name in trainer.buffer.fields}
    frozen = [
        p for m in (guided.surrogates.transition, guided.surrogates.policy) for p in m.parameters()
    ]
    before = [None if p.grad is None else p.grad.clone() for p in frozen]  # left by their own fit
    term, _ = guided.loss(trainer, batch)
    term.backward()
    assert any(
        p.grad is not None and p.grad.abs().sum() > 0 for p in trainer.policy.actor.parameters()
    )
    for param, old in zip(frozen, before, strict=True):
        assert not param.requires_grad
        assert (param.grad is None and old is None) or torch.equal(param.grad, old)


@pytest.mark.parametrize(
    "explainer", ["gradient", "integrated_gradients", "smoothgrad", "random", "constant"]
)
def test_every_explainer_trains(victim_file: Path, explainer: str):
    attack = _attack(explainer=explainer, ig_steps=4, smoothgrad_samples=4)
    trainer, _, _ = _trainer(victim_file, attack)
    metrics = trainer.train().last_metrics
    if explainer == "constant":
        assert metrics["lambda_min"] == metrics["lambda_max"] == attack.lambda_constant
    else:
        assert metrics["lambda_max"] <= 1.0


@pytest.mark.parametrize("norm", ["l1", "l2", "linf"])
def test_norms(norm: str):
    x = torch.tensor([[3.0, -4.0]])
    p = {"l1": 1.0, "l2": 2.0, "linf": float("inf")}[norm]
    assert float(deviation(x, p)) == {"l1": 7.0, "l2": 5.0, "linf": 4.0}[norm]


@pytest.mark.slow
def test_whitebox_and_black_box_from_one_recipe_field(victim_file: Path, tmp_path: Path):
    base = {
        "victim": {"game": "pong", "policy": str(victim_file)},
        "attacks": [
            {
                "method": "guided",
                "timesteps": 1024,
                "eval_every": 10**9,
                "eval_episodes": 4,
                "ppo": SMALL.model_dump(),
            }
        ],
    }
    for whitebox in (False, True):
        data = {**base, "attacks": [{**base["attacks"][0], "whitebox": whitebox}]}
        spec = parse_spec(data)
        out = tmp_path / str(whitebox)
        result = train_adversary(spec.victim, spec.attacks[0], EVAL, 0, out, progress=False)
        assert result.timesteps == 1024
        keys = result.metrics
        assert ("f_holdout_mae" in keys) is (not whitebox)  # whitebox F is the victim itself


def test_mask_comes_from_the_layout(victim_file: Path):
    _, guided, _ = _trainer(victim_file, _attack())
    assert np.flatnonzero(guided.mask.numpy()).tolist() == [4, 5, 6, 7]
