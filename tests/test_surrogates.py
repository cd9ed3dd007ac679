"""The guided attack's surrogates F and H learn known victims and transitions."""

from __future__ import annotations

import io

import pytest
import torch

from robustrl.attacks.surrogates import (
    PolicySurrogate,
    SurrogateTrainer,
    TransitionSurrogate,
    encode_action,
    flatten_rollout,
)
from robustrl.policies.actor_critic import ActionSpec
from robustrl.specs import SurrogateConfig

OBS, T, N = 8, 64, 16  # rollouts of T x N = 1024 rows
BOX2 = ActionSpec("box", (2,), (-1.0, -1.0), (1.0, 1.0))
DISCRETE3 = ActionSpec("discrete", n=3)


class World:
    """A known victim and transition: a_v = victim(o), o' = o + 0.1 * (Wv[a_v] + Wa a_a)."""

    def __init__(self, victim: str = "box", seed: int = 0) -> None:
        self.gen = torch.Generator().manual_seed(seed)
        self.victim = victim
        self.w_pi = torch.randn(OBS, 2 if victim == "box" else 4, generator=self.gen) * 0.7
        self.w_v = torch.randn(3, OBS, generator=self.gen)
        self.w_a = torch.randn(2, OBS, generator=self.gen)

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        out = obs @ self.w_pi
        return torch.tanh(out) if self.victim == "box" else out.argmax(-1)

    def rollout(self, garbage: float = 1e3) -> dict[str, torch.Tensor]:
        obs = torch.randn(T, N, OBS, generator=self.gen)
        act_v = torch.randint(0, 3, (T, N), generator=self.gen)
        act_a = torch.rand(T, N, 2, generator=self.gen) * 2 - 1
        nxt = obs + 0.1 * (self.w_v[act_v] + act_a @ self.w_a)
        valid = torch.rand(T, N, generator=self.gen) > 0.3
        junk = garbage * torch.randn(T, N, OBS, generator=self.gen)
        nxt = torch.where(valid.unsqueeze(-1), nxt, junk)
        return {"obs_v": obs, "act_v": act_v, "act_a": act_a, "next_obs_v": nxt, "valid": valid}

    def policy_rollout(self) -> dict[str, torch.Tensor]:
        data = self.rollout()
        data["act_v"] = self.act(data["obs_v"])
        return data


def config(**kw) -> SurrogateConfig:
    base = {"learning_rate": 3e-3, "epochs": 4, "batch_size": 128, "holdout_fraction": 0.1}
    return SurrogateConfig(**{**base, **kw})


def policy_trainer(action: ActionSpec, seed: int = 0, **kw) -> SurrogateTrainer:
    torch.manual_seed(seed)
    policy = PolicySurrogate(OBS, action, [64, 64], eps_a=0.02)
    transition = TransitionSurrogate(OBS, action, BOX2, [16])  # fits noise here, unchecked
    return SurrogateTrainer(policy, transition, config(**kw), seed)


def transition_trainer(seed: int = 0, **kw) -> SurrogateTrainer:
    torch.manual_seed(seed)
    transition = TransitionSurrogate(OBS, DISCRETE3, BOX2, [40, 16], eps_s=0.005)
    return SurrogateTrainer(None, transition, config(**kw), seed)


def test_box_policy_surrogate_learns_victim():
    world = World("box")
    trainer = policy_trainer(BOX2, replay_rollouts=2)
    history = [trainer.fit(world.policy_rollout()) for _ in range(6)]
    maes = [m["f_holdout_mae"] for m in history]
    assert maes[-1] < maes[0] / 3
    assert maes[-1] < 0.05
    assert history[-1]["f_holdout_loss"] < history[0]["f_holdout_loss_before"]
    assert history[-1]["f_holdout_max_err"] >= maes[-1]
    assert history[-1]["f_train_rows"] == 2 * (T * N - round(0.1 * T * N))
    obs = torch.randn(5, OBS)
    predicted = trainer.policy.predict(obs)
    assert predicted.shape == (5, 2)


def test_discrete_policy_surrogate_reaches_high_accuracy():
    world = World("discrete")
    spec = ActionSpec("discrete", n=4)
    trainer = policy_trainer(spec)
    for _ in range(6):
        metrics = trainer.fit(world.policy_rollout())
    assert metrics["f_holdout_accuracy"] > 0.9
    assert "f_holdout_mae" not in metrics
    probs = trainer.policy.predict(torch.randn(5, OBS))
    assert probs.shape == (5, 4)
    torch.testing.assert_close(probs.sum(-1), torch.ones(5))


def test_transition_surrogate_learns_and_ignores_invalid_rows():
    world = World()
    rollouts = [world.rollout() for _ in range(5)]
    trainer = transition_trainer()
    history = [trainer.fit(r) for r in rollouts]
    last = history[-1]
    assert 0.6 < last["h_valid_fraction"] < 0.8
    assert last["h_rows"] == float(rollouts[-1]["valid"].sum())
    assert last["h_holdout_mae"] < 0.2 * last["h_holdout_static_mae"]
    assert last["h_holdout_mae"] < history[0]["h_holdout_mae"]
    # Different garbage in the invalid rows: bit-identical surrogate.
    other = transition_trainer()
    for r in rollouts:
        changed = dict(r)
        changed["next_obs_v"] = torch.where(
            r["valid"].unsqueeze(-1), r["next_obs_v"], -r["next_obs_v"] + 7.0
        )
        other_metrics = other.fit(changed)
    assert other_metrics == last
    probe = flatten_rollout(rollouts[0])
    args = (probe["obs_v"], probe["act_v"], probe["act_a"])
    torch.testing.assert_close(trainer.transition(*args), other.transition(*args), rtol=0, atol=0)


def test_transition_loss_masks_invalid_rows():
    world = World()
    data = flatten_rollout(world.rollout())
    h = TransitionSurrogate(OBS, DISCRETE3, BOX2, [16])
    args = (data["obs_v"], data["act_v"], data["act_a"], data["next_obs_v"])
    masked = h.loss(*args, valid=data["valid"])
    v = data["valid"]
    expected = h.loss(*(a[v] for a in args))
    torch.testing.assert_close(masked, expected)
    assert float(h.loss(*args).detach()) > 100 * float(
        masked.detach()
    )  # the garbage would dominate


@pytest.mark.parametrize("residual", [True, False])
def test_gradients_flow_to_adversary_action(residual):
    torch.manual_seed(0)
    h = TransitionSurrogate(OBS, DISCRETE3, BOX2, [40, 16], predict_residual=residual)
    f = PolicySurrogate(OBS, BOX2, [64, 64])
    h.update_normalizers(
        torch.randn(64, OBS), torch.randint(0, 3, (64,)), torch.rand(64, 2), torch.randn(64, OBS)
    )
    obs, act_v = torch.randn(6, OBS), torch.randint(0, 3, (6,))
    act_a = torch.rand(6, 2, requires_grad=True)
    predicted = h(obs, act_v, act_a)
    (grad,) = torch.autograd.grad(f(predicted).sum() + predicted.sum(), act_a)
    assert grad.shape == (6, 2) and torch.all(grad.abs().sum(-1) > 0)
    # A Discrete adversary can be fed probabilities, and gets gradients through them.
    h_disc = TransitionSurrogate(OBS, DISCRETE3, ActionSpec("discrete", n=4), [16])
    probs = torch.rand(6, 4).softmax(-1).requires_grad_()
    (grad,) = torch.autograd.grad(h_disc(obs, act_v, probs).sum(), probs)
    assert grad.abs().sum() > 0


def test_residual_forward_adds_observation():
    torch.manual_seed(0)
    h = TransitionSurrogate(OBS, DISCRETE3, BOX2, [16], predict_residual=True)
    obs, act_v, act_a = torch.randn(4, OBS), torch.randint(0, 3, (4,)), torch.rand(4, 2)
    residual = h.net(h.normalizer(h.inputs(obs, act_v, act_a)))
    torch.testing.assert_close(h(obs, act_v, act_a), obs + residual)  # unit stats at init
    assert h.inputs(obs, act_v, act_a).shape == (4, OBS + 3 + 2)


def test_state_dict_round_trip():
    world = World("box")
    trainer = policy_trainer(BOX2, replay_rollouts=2)
    trainer.fit(world.policy_rollout())
    trainer.fit(world.policy_rollout())
    buffer = io.BytesIO()
    torch.save(trainer.state_dict(), buffer)
    buffer.seek(0)
    state = torch.load(buffer, weights_only=True)
    clone = policy_trainer(BOX2, seed=99, replay_rollouts=2)
    clone.load_state_dict(state)
    obs = torch.randn(10, OBS)
    act_v, act_a = torch.rand(10, 2), torch.rand(10, 2)
    torch.testing.assert_close(clone.policy(obs), trainer.policy(obs), rtol=0, atol=0)
    torch.testing.assert_close(
        clone.transition(obs, act_v, act_a), trainer.transition(obs, act_v, act_a), rtol=0, atol=0
    )
    # Optimizer, replay and random state came along: the next fit is identical too.
    nxt = world.policy_rollout()
    assert clone.fit(nxt) == trainer.fit(nxt)
    torch.testing.assert_close(clone.policy(obs), trainer.policy(obs), rtol=0, atol=0)


def test_no_holdout_and_rollout_validation():
    world = World("box")
    trainer = policy_trainer(BOX2, holdout_fraction=0.0, epochs=1)
    metrics = trainer.fit(world.policy_rollout())
    assert "f_holdout_loss" not in metrics and "f_train_loss" in metrics
    bad = world.policy_rollout()
    del bad["valid"]
    with pytest.raises(KeyError, match="valid"):
        trainer.fit(bad)
    bad = world.policy_rollout()
    bad["act_a"] = bad["act_a"][:-1]
    with pytest.raises(ValueError, match="act_a"):
        trainer.fit(bad)


def test_encode_action():
    assert encode_action(DISCRETE3, torch.tensor([0, 2])).tolist() == [[1, 0, 0], [0, 0, 1]]
    assert encode_action(DISCRETE3, torch.tensor([0.0, 2.0])).tolist() == [[1, 0, 0], [0, 0, 1]]
    probs = torch.rand(2, 3)
    assert encode_action(DISCRETE3, probs) is probs
    assert encode_action(BOX2, torch.ones(5, 2)).shape == (5, 2)


def test_build_from_config():
    cfg = SurrogateConfig()
    trainer = SurrogateTrainer.build(13, BOX2, BOX2, cfg, eps_a=0.05, eps_s=0.01)
    assert [m.out_features for m in trainer.policy.net if hasattr(m, "out_features")] == [64, 64, 2]
    sizes = [m.out_features for m in trainer.transition.net if hasattr(m, "out_features")]
    assert sizes == [40, 16, 13] and trainer.transition.in_dim == 17
    whitebox = SurrogateTrainer.build(13, BOX2, BOX2, cfg, eps_a=0.05, eps_s=0.01, whitebox=True)
    assert whitebox.policy is None and "policy" not in whitebox.state_dict()
