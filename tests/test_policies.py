"""Policies: networks, saving and loading by every reference kind, shape checks, trust."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import pong_shaped_gym_env

from robustrl.errors import PolicyLoadError
from robustrl.games import make
from robustrl.policies.actor_critic import ActorCritic, architecture_for
from robustrl.policies.card import PolicyCard
from robustrl.policies.io import export_torchscript, load_policy, save_policy
from robustrl.policies.normalizer import RunningNorm
from robustrl.specs import PolicyRef, PPOConfig


@pytest.fixture
def pong():
    return make("pong", num_envs=4, seed=0)


def _model(game, seat: int = 1) -> ActorCritic:
    torch.manual_seed(0)
    model = ActorCritic(
        architecture_for(game.observation_spaces[seat], game.action_spaces[seat], PPOConfig())
    )
    model.normalizer.update(torch.randn(256, 13) * 2 + 1)
    return model


def _card(game, model: ActorCritic, seat: int | None = 1) -> PolicyCard:
    return PolicyCard(
        architecture=model.arch.to_dict(),
        game={"id": game.id},
        seat=seat,
        observation_shape=[13],
        action=model.arch.action.to_dict(),
    )


def test_running_norm_matches_numpy():
    norm = RunningNorm(3)
    data = np.random.default_rng(0).normal(3.0, 2.0, size=(1000, 3))
    for chunk in np.array_split(data, 7):
        norm.update(torch.as_tensor(chunk))
    np.testing.assert_allclose(norm.mean.numpy(), data.mean(0), rtol=1e-6)
    np.testing.assert_allclose(norm.var.numpy(), data.var(0), rtol=1e-3)
    out = norm(torch.as_tensor(data, dtype=torch.float32))
    assert abs(float(out.mean())) < 1e-3 and abs(float(out.std()) - 1) < 1e-2


def test_evaluate_matches_torch_distributions(pong):
    model = _model(pong)
    obs = torch.randn(32, 13)
    actions, logp = model.sample(obs)
    newlogp, entropy, value = model.evaluate(obs, actions)
    torch.testing.assert_close(newlogp, logp, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(entropy, model.distribution(obs).entropy().sum(-1))
    assert value.shape == (32,)


def test_safetensors_round_trip_with_card(pong, tmp_path: Path):
    model = _model(pong)
    path = save_policy(model, tmp_path / "victim.safetensors", _card(pong, model))
    assert path.is_file() and (tmp_path / "victim.json").is_file()
    assert not list(tmp_path.glob("*.tmp"))
    loaded = load_policy(str(path), pong, 1)
    assert loaded.seat == 1 and loaded.card.architecture["hidden_sizes"] == [64, 64]
    obs = np.random.default_rng(0).normal(size=(8, 13)).astype(np.float32)
    expected = model(torch.as_tensor(obs)).detach().numpy()
    np.testing.assert_allclose(loaded.actor.act(obs, deterministic=True), expected, atol=1e-6)


def test_policy_that_does_not_fit_the_game(tmp_path: Path):
    mpe = make(
        {"id": "mpe2.simple_push_v3:parallel_env", "kwargs": {"continuous_actions": True}},
        trust=True,
    )
    pong = make("pong")
    model = _model(pong)
    path = save_policy(model, tmp_path / "p.safetensors", _card(pong, model))
    with pytest.raises(PolicyLoadError, match="13-dim observations"):
        load_policy(str(path), mpe, 0)


def test_corrupt_safetensors_file(pong, tmp_path: Path):
    model = _model(pong)
    path = save_policy(model, tmp_path / "p.safetensors", _card(pong, model))
    path.write_bytes(b"\x00garbage" * 10)
    with pytest.raises(PolicyLoadError, match="not a valid safetensors file"):
        load_policy(str(path), pong, 1)


def test_weights_that_do_not_match_the_card(pong, tmp_path: Path):
    model = _model(pong)
    path = save_policy(model, tmp_path / "p.safetensors", _card(pong, model))
    card = json.loads((tmp_path / "p.json").read_text())
    card["architecture"]["hidden_sizes"] = [32, 32]
    (tmp_path / "p.json").write_text(json.dumps(card))
    with pytest.raises(PolicyLoadError, match="has shape"):
        load_policy(str(path), pong, 1)


def test_missing_or_malformed_card(pong, tmp_path: Path):
    model = _model(pong)
    path = save_policy(model, tmp_path / "p.safetensors", _card(pong, model))
    (tmp_path / "p.json").write_text("{not json")
    with pytest.raises(PolicyLoadError, match="malformed policy card"):
        load_policy(str(path), pong, 1)
    (tmp_path / "p.json").unlink()
    with pytest.raises(PolicyLoadError, match="card is missing"):
        load_policy(str(path), pong, 1)


def test_torchscript(pong, tmp_path: Path):
    model = _model(pong)
    path = export_torchscript(model, tmp_path / "p.pt")
    loaded = load_policy(str(path), pong, 0)
    obs = np.zeros((3, 13), dtype=np.float32)
    np.testing.assert_allclose(
        loaded.actor.act(obs), model(torch.as_tensor(obs)).detach().numpy(), atol=1e-6
    )
    (tmp_path / "bad.pt").write_bytes(b"nope")
    with pytest.raises(PolicyLoadError, match="not a TorchScript file"):
        load_policy(str(tmp_path / "bad.pt"), pong, 0)


def test_scripted_references(pong):
    for name in ("random", "tracker", "passive"):
        actions = load_policy(name, pong, 0, seed=1).actor.act(np.zeros((4, 13), np.float32))
        assert actions.shape == (4, 2)
    mpe = make(
        {"id": "mpe2.simple_push_v3:parallel_env", "kwargs": {"continuous_actions": True}},
        trust=True,
    )
    with pytest.raises(PolicyLoadError, match="pong only"):
        load_policy("tracker", mpe, 0)


def test_untrusted_python_reference_is_refused(pong):
    with pytest.raises(PolicyLoadError, match="trust"):
        load_policy("python:os:getcwd", pong, 0)


def test_trusted_python_reference(pong, tmp_path: Path, monkeypatch):
    (tmp_path / "my_agents.py").write_text(
        "import numpy as np\n"
        "class Still:\n"
        "    def act(self, obs, deterministic=True):\n"
        "        return np.zeros((len(obs), 2), np.float32)\n"
        "def make():\n    return Still()\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    ref = PolicyRef(ref="python:my_agents:make", trust=True)
    assert load_policy(ref, pong, 0).actor.act(np.zeros((2, 13))).shape == (2, 2)


def test_unknown_zoo_agent(pong):
    with pytest.raises(PolicyLoadError, match="unknown zoo agent"):
        load_policy("zoo:pong/nobody", pong, 1)


@pytest.mark.parametrize("policy_kwargs", [None, {"net_arch": [32, 16]}])
def test_sb3_zip_is_read_without_unpickling(pong, tmp_path: Path, policy_kwargs):
    sb3 = pytest.importorskip("stable_baselines3")
    model = sb3.PPO(
        "MlpPolicy",
        pong_shaped_gym_env(),
        n_steps=64,
        batch_size=32,
        policy_kwargs=policy_kwargs,
        seed=0,
    )
    model.save(tmp_path / "agent.zip")
    loaded = load_policy(f"sb3:{tmp_path / 'agent.zip'}", pong, 0)
    obs = np.random.default_rng(0).normal(size=(5, 13)).astype(np.float32)
    expected, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(np.clip(loaded.actor.act(obs), -1, 1), expected, atol=1e-5)


def test_sb3_zip_with_pickled_kwargs_needs_trust(pong, tmp_path: Path):
    sb3 = pytest.importorskip("stable_baselines3")
    model = sb3.PPO(
        "MlpPolicy",
        pong_shaped_gym_env(),
        n_steps=64,
        batch_size=32,
        policy_kwargs={"activation_fn": torch.nn.ReLU},
        seed=0,
    )
    model.save(tmp_path / "agent.zip")
    with pytest.raises(PolicyLoadError, match="trust: true"):
        load_policy(f"sb3:{tmp_path / 'agent.zip'}", pong, 0)
    loaded = load_policy(PolicyRef(ref=f"sb3:{tmp_path / 'agent.zip'}", trust=True), pong, 0)
    assert loaded.module.arch.activation == "relu"
    obs = np.random.default_rng(1).normal(size=(5, 13)).astype(np.float32)
    expected, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(np.clip(loaded.actor.act(obs), -1, 1), expected, atol=1e-5)


def test_sb3_not_a_zip(pong, tmp_path: Path):
    (tmp_path / "x.zip").write_bytes(b"plain")
    with pytest.raises(PolicyLoadError, match="not a Stable-Baselines3 zip"):
        load_policy(f"sb3:{tmp_path / 'x.zip'}", pong, 0)


def test_fresh_critic_keeps_the_actor(pong):
    model = _model(pong)
    clone = model.with_fresh_critic(seed=3)
    obs = torch.randn(4, 13)
    torch.testing.assert_close(clone(obs), model(obs))
    assert not torch.equal(clone.critic[0].weight, model.critic[0].weight)
