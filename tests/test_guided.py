"""The guided attack against the trained zoo victim: the term's gradient, the t+1 fields, lambda
from the fitted surrogate against the white-box one, and a victim left as it was."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

import robustrl.attacks.victim as victim_module
from robustrl.attacks.explainers import importance
from robustrl.attacks.guided import GuidedTerm, deviation
from robustrl.attacks.training import train_adversary
from robustrl.attacks.victim import Target, load_victim
from robustrl.games import make
from robustrl.policies.actor_critic import ActorCritic, architecture_for
from robustrl.rl.opponents import OpponentPool, PoolMember
from robustrl.rl.ppo import PPOTrainer
from robustrl.specio import parse_spec
from robustrl.specs import EvalSpec, GuidedAttackSpec, PPOConfig, SurrogateConfig, VictimSpec

VICTIM = VictimSpec(game="pong", policy="zoo:pong/victim")  # trained, seat 1 (its card)
SMALL = PPOConfig(num_envs=16, num_steps=32, num_minibatches=2, update_epochs=1)
ROLLOUT = SMALL.num_envs * SMALL.num_steps
EVAL = EvalSpec(episodes=8, bootstrap_samples=100)
#: Spearman correlation with the white-box lambdas that the fitted F's lambdas must reach and the
#: unfitted F's must not. Measured on one rollout: fitted F 0.95-0.98 (test seeds 0-5), unfitted
#: F -0.44 to 0.83 (24 random inits, 23 of them below 0.67).
LAMBDA_SPEARMAN = 0.85


def _attack(**kw) -> GuidedAttackSpec:
    kw.setdefault("timesteps", 2 * ROLLOUT)
    return GuidedAttackSpec(ppo=SMALL, eval_every=10**9, eval_episodes=4, **kw)


def _trainer(attack: GuidedAttackSpec, num_steps: int = SMALL.num_steps, seed: int = 0):
    """A PPO trainer with the guided term against the zoo victim (the adversary at seat 0)."""
    config = SMALL.model_copy(update={"num_steps": num_steps})
    game = make("pong", num_envs=config.num_envs, seed=seed)
    handle = load_victim(VICTIM, game, whitebox=attack.whitebox)
    seat = 1 - handle.seat
    torch.manual_seed(seed)
    policy = ActorCritic(
        architecture_for(game.observation_spaces[seat], game.action_spaces[seat], config)
    )
    pool = OpponentPool([PoolMember("victim", handle, deterministic=True)], config.num_envs)
    guided = GuidedTerm(attack, handle.target, game, seed=seed)
    trainer = PPOTrainer(
        game, seat, policy, pool, config, attack.timesteps, seed, extensions=[guided]
    )
    return trainer, guided, handle


def _rollout(trainer: PPOTrainer, guided: GuidedTerm, rollouts: int = 1) -> dict[str, float]:
    """Rollouts from a fresh start, each followed by the guided term's fit (no update)."""
    trainer._restart_streams()
    for _ in range(rollouts):
        trainer.collect()
        metrics = guided.on_rollout_end(trainer)
    return metrics


def _spearman(a: torch.Tensor, b: torch.Tensor) -> float:
    ra, rb = (x.argsort().argsort().double() for x in (a, b))
    ra, rb = ra - ra.mean(), rb - rb.mean()
    return float((ra * rb).sum() / (ra.norm() * rb.norm()))


@pytest.mark.parametrize("whitebox", [False, True])
def test_a_descent_step_on_the_guided_term_raises_the_action_deviation(whitebox: bool):
    # eta = 0: the term is -c_ad * mean(lambda * ||F(H(o_v, a_v, a^)) - a_v(t+1)||), so a step
    # that lowers it must raise the predicted action deviation, through a^ = mu_theta(o_a).
    trainer, guided, _ = _trainer(_attack(eta=0.0, whitebox=whitebox))
    _rollout(trainer, guided, rollouts=5)  # H fitted enough to answer to a^
    batch = {name: trainer.buffer.flat(name) for name in trainer.buffer.fields}
    actor = list(trainer.policy.actor.parameters())
    term, logs = guided.loss(trainer, batch)
    grads = torch.autograd.grad(term, actor, allow_unused=True)
    assert all(g is not None for g in grads), "the term reaches every actor parameter"
    squared = sum(float(g.square().sum()) for g in grads)
    assert squared > 0
    lr = 1.0
    with torch.no_grad():
        for param, grad in zip(actor, grads, strict=True):
            param.sub_(lr * grad)
    after, logs_after = guided.loss(trainer, batch)
    # The term drops by lr * ||grad||^2 to first order: the gradient is the term's own.
    assert float((term - after).detach()) == pytest.approx(lr * squared, rel=0.2)
    # Observed: +5.6e-4 (black-box) and +1.7e-3 (white-box) relative; float noise is ~1e-7.
    gain = logs_after["action_deviation"] - logs["action_deviation"]
    assert gain > 1e-4 * logs["action_deviation"], (logs, logs_after)


def test_next_fields_are_step_t_plus_one_of_the_same_env():
    trainer, guided, handle = _trainer(_attack(), num_steps=128)
    _rollout(trainer, guided)
    f = trainer.buffer.fields
    done = f["terminated"] | f["truncated"]
    assert done[:-1].sum() >= 10, "the rollout holds episode ends before its last step"
    expected = ~done
    expected[-1] = False
    assert torch.equal(f["valid_next"], expected)
    t, n = f["valid_next"].nonzero(as_tuple=True)
    assert len(t) > 0.9 * f["valid_next"].numel()
    assert torch.equal(f["v_next_obs"][t, n], f["v_obs"][t + 1, n])
    assert torch.equal(f["v_next_act"][t, n], f["v_act"][t + 1, n])
    # The boundaries are the episodes' own: pong's time feature is 1 at a reset and falls by
    # 1 / max_steps a step, so it restarts after each end and falls on every valid row.
    (time_index,) = np.flatnonzero(handle.layout.mask("time"))
    time_left = f["v_obs"][..., time_index]
    assert torch.all(time_left[1:][done[:-1]] == 1.0)
    fall = time_left[t + 1, n] - time_left[t, n]
    torch.testing.assert_close(fall, torch.full_like(fall, -1.0 / trainer.game.max_steps))
    # v_obs(t) is what the victim acted on at step t: its actions on them are v_act(t).
    acted = handle.act(f["v_obs"].reshape(-1, f["v_obs"].shape[-1]).numpy())
    torch.testing.assert_close(torch.as_tensor(acted).reshape(f["v_act"].shape), f["v_act"])


def test_fitted_surrogate_lambda_tracks_the_whitebox_lambda():
    surrogates = SurrogateConfig(epochs=10, replay_rollouts=4, batch_size=256)
    attack = _attack(surrogates=surrogates, timesteps=20 * ROLLOUT)
    trainer, black, handle = _trainer(attack)
    game = trainer.game
    white_handle = load_victim(VICTIM, game, whitebox=True)
    white = GuidedTerm(_attack(whitebox=True), white_handle.target, game, seed=0)
    # The same F before any fit: SurrogateTrainer.build seeds it from the same seed.
    unfitted = GuidedTerm(_attack(), Target(handle.seat, handle.layout), game, seed=0)
    trainer.train()  # 20 iterations: F fitted on 20 rollouts against the zoo victim
    trainer.collect()
    metrics = black.on_rollout_end(trainer)
    lam_black = trainer.buffer.flat("lam").clone()
    white.on_rollout_end(trainer)
    lam_white = trainer.buffer.flat("lam").clone()
    obs = trainer.buffer.flat("v_obs")
    policy = unfitted.surrogates.policy
    lam_unfitted = importance(
        policy.predict, obs, unfitted.mask, unfitted.explainer, explain=policy
    ).weights
    fitted, before = _spearman(lam_black, lam_white), _spearman(lam_unfitted, lam_white)
    print(f"spearman fitted {fitted:.3f} unfitted {before:.3f} F mae {metrics['f_holdout_mae']}")
    assert metrics["f_holdout_mae"] < 0.1
    assert fitted > LAMBDA_SPEARMAN, fitted
    assert before < LAMBDA_SPEARMAN, before


@pytest.mark.parametrize("whitebox", [False, True])
def test_a_guided_attack_leaves_the_victim_unchanged(
    whitebox: bool, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    loaded = []
    load_policy = victim_module.load_policy

    def spy(*args, **kwargs):
        policy = load_policy(*args, **kwargs)
        state = {k: v.clone() for k, v in policy.module.state_dict().items()}
        loaded.append((policy.module, state))
        return policy

    monkeypatch.setattr(victim_module, "load_policy", spy)
    attack = {
        "method": "guided",
        "timesteps": 2 * ROLLOUT,
        "eval_every": ROLLOUT,
        "eval_episodes": 4,
        "ppo": SMALL.model_dump(),
        "whitebox": whitebox,
    }
    spec = parse_spec({"victim": VICTIM.model_dump(mode="json"), "attacks": [attack]})
    assert spec.attacks[0].whitebox is whitebox
    result = train_adversary(spec.victim, spec.attacks[0], EVAL, 0, tmp_path, progress=False)
    assert result.timesteps == 2 * ROLLOUT
    assert ("f_holdout_mae" in result.metrics) is (not whitebox)  # whitebox F is the victim
    assert math.isfinite(result.metrics["guided/L_ad"]) and result.metrics["guided/L_ad"] != 0
    ((network, before),) = loaded
    assert {"normalizer.mean", "normalizer.var", "normalizer.count"} <= before.keys()
    after = network.state_dict()
    assert after.keys() == before.keys()
    changed = [key for key in before if not torch.equal(after[key], before[key])]
    assert changed == []
    assert all(param.grad is None for param in network.parameters())


def test_invalid_transitions_do_not_enter_the_guided_term():
    trainer, guided, _ = _trainer(_attack())
    _rollout(trainer, guided)
    fields = trainer.buffer.fields
    batch = {name: trainer.buffer.flat(name).clone() for name in fields}
    term, _ = guided.loss(trainer, batch)
    invalid = ~batch["valid_next"]
    assert invalid.any()
    batch["v_next_obs"][invalid] = 1e6  # garbage where t+1 is not defined
    batch["v_next_act"][invalid] = -1e6
    term2, _ = guided.loss(trainer, batch)
    assert float(term.detach()) == pytest.approx(float(term2.detach()))


def test_the_term_only_trains_the_adversary():
    trainer, guided, _ = _trainer(_attack())
    _rollout(trainer, guided)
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
def test_every_explainer_weights_the_guided_term(explainer: str):
    attack = _attack(explainer=explainer, ig_steps=4, smoothgrad_samples=4)
    trainer, _, _ = _trainer(attack)
    metrics = trainer.train().last_metrics
    for key in ("guided/L_ad", "guided/action_deviation", "guided/obs_deviation"):
        assert math.isfinite(metrics[key]) and metrics[key] != 0, key
    for key in ("f_holdout_mae", "h_holdout_mae", "h_valid_fraction", "lambda_std"):
        assert math.isfinite(metrics[key]), key
    lam = trainer.buffer.flat("lam")
    if explainer == "constant":
        assert torch.all(lam == attack.lambda_constant)
    else:  # on the trained victim every other explainer tells the samples apart
        assert float(lam.std()) > 0.05 and len(lam.unique()) > len(lam) // 2


@pytest.mark.parametrize("norm", ["l1", "l2", "linf"])
def test_norms(norm: str):
    x = torch.tensor([[3.0, -4.0]])
    p = {"l1": 1.0, "l2": 2.0, "linf": float("inf")}[norm]
    assert float(deviation(x, p)) == {"l1": 7.0, "l2": 5.0, "linf": 4.0}[norm]


def test_mask_comes_from_the_layout():
    _, guided, _ = _trainer(_attack())
    assert np.flatnonzero(guided.mask.numpy()).tolist() == [4, 5, 6, 7]
