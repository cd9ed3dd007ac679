"""Whitebox code on a recurrent (LSTM) victim: the guided attack's F and its explainers read the
victim's network at the memory it acted with, and the report's saliency takes the gradient of
each step's action along the episode."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import torch
from test_recurrent_training import _lstm_victim, small_lstm

from robustrl.attacks.explainers import gradient, integrated_gradients, smoothgrad
from robustrl.attacks.guided import GuidedTerm
from robustrl.attacks.recurrent_victim import AtMemory, PolicyMemory, stacked
from robustrl.attacks.victim import VictimHandle
from robustrl.games import make
from robustrl.policies.actor_critic import ActorCritic, architecture_for
from robustrl.policies.recurrent import LSTMActorCritic, RecurrentActor
from robustrl.rl.opponents import OpponentPool, PoolMember
from robustrl.rl.ppo import PPOTrainer
from robustrl.specs import GuidedAttackSpec, PPOConfig

CONFIG = PPOConfig(num_envs=4, num_steps=64, num_minibatches=2, update_epochs=1)


class _StateRecording(RecurrentActor):
    """A recurrent actor that logs the memory it acts with, the observations and its actions."""

    def __init__(self, module: LSTMActorCritic) -> None:
        super().__init__(module)
        self.log: list[tuple[torch.Tensor, np.ndarray, np.ndarray]] = []

    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        n = len(obs)
        fresh = self.state is None or self.state[0].shape[0] != n
        memory = self.module.initial_state(n) if fresh else self.state
        assert memory is not None
        before = stacked(memory).clone()
        action = super().act(obs, deterministic)
        self.log.append((before, np.asarray(obs, dtype=np.float32).copy(), action.copy()))
        return action


def _whitebox_trainer(iterations: int, checkpoint_every: int):
    """The guided whitebox term against an LSTM victim at seat 0 of pong (the adversary at 1)."""
    victim = small_lstm(seed=4)
    game = make("pong", num_envs=CONFIG.num_envs, seed=5)
    actor = _StateRecording(victim)
    handle = VictimHandle(actor.act, 0, game.layouts[0], True, victim)
    torch.manual_seed(0)
    adversary = ActorCritic(
        architecture_for(game.observation_spaces[1], game.action_spaces[1], CONFIG)
    )
    timesteps = iterations * CONFIG.num_envs * CONFIG.num_steps
    attack = GuidedAttackSpec(
        timesteps=timesteps, ppo=CONFIG, whitebox=True, eval_every=10**9, eval_episodes=4
    )
    guided = GuidedTerm(attack, handle.target, game, seed=0)
    pool = OpponentPool([PoolMember("victim", handle, deterministic=True)], CONFIG.num_envs)
    trainer = PPOTrainer(
        game, 1, adversary, pool, CONFIG, timesteps, 0, extensions=[guided],
        checkpoint_every=checkpoint_every,
    )  # fmt: skip
    return trainer, guided, actor


def test_the_guided_term_reads_an_lstm_victim_at_the_memory_it_acted_with():
    """Over rollouts with episode ends and a game reset (a checkpoint boundary), the stored
    memory of every step is the one the victim acted with; F at that memory gives the victim's
    actions, and F(o_v(t+1)) at the next step's memory its next action where t + 1 is valid."""
    trainer, guided, actor = _whitebox_trainer(iterations=4, checkpoint_every=2)
    steps, n = CONFIG.num_steps, CONFIG.num_envs
    checked: list[dict[str, float]] = []

    def check(metrics, trainer):
        f = trainer.buffer.fields
        logged = actor.log[-steps:]
        memory = torch.stack([m for m, _, _ in logged])
        assert torch.equal(f["v_mem"], memory)
        assert np.array_equal(f["v_obs"].numpy(), np.stack([o for _, o, _ in logged]))
        flat = trainer.buffer.flat
        with torch.no_grad():
            acted = guided._f(flat("v_obs"), flat("v_mem"))
            valid = flat("valid_next")
            nxt = guided._f(flat("v_next_obs")[valid], flat("v_next_mem")[valid])
        torch.testing.assert_close(acted, flat("v_act"), rtol=0, atol=1e-6)
        torch.testing.assert_close(nxt, flat("v_next_act")[valid], rtol=0, atol=1e-6)
        ends = (f["terminated"] | f["truncated"]).numpy()
        checked.append({"ends": float(ends.sum()), "lam_std": metrics["lambda_std"]})
        assert math.isfinite(metrics["guided/L_ad"])

    trainer.train(check)
    assert len(checked) == 4 and sum(c["ends"] for c in checked) > 0
    assert all(c["lam_std"] > 0 for c in checked)  # lambda varies over the batch
    # Iteration 2 began at a checkpoint boundary, where the game was reset: zero memory there.
    assert len(actor.log) == 4 * steps
    first_of_third = actor.log[2 * steps][0]
    assert torch.equal(first_of_third, torch.zeros(n, first_of_third.shape[1]))
    assert float(actor.log[2 * steps - 1][0].abs().sum()) > 0  # and not before it


def test_explainers_read_each_row_of_an_lstm_victim_at_its_own_memory():
    """Integrated gradients and SmoothGrad stack copies of the batch; each copy of row b is read
    at b's memory: the batch's attributions equal each row's, computed alone."""
    model = small_lstm(seed=1)
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(5, 13, generator=gen)
    memory = torch.randn(5, 2 * model.arch.cell_size, generator=gen)
    noise = torch.randn(3, 5, 13, generator=gen)
    together = {
        "gradient": gradient(AtMemory(model, memory), x),
        "ig": integrated_gradients(AtMemory(model, memory), x, steps=4),
        "sg": smoothgrad(AtMemory(model, memory), x, samples=3, noise=noise),
    }
    for b in range(5):
        f = AtMemory(model, memory[b : b + 1])
        alone = {
            "gradient": gradient(f, x[b : b + 1]),
            "ig": integrated_gradients(f, x[b : b + 1], steps=4),
            "sg": smoothgrad(f, x[b : b + 1], samples=3, noise=noise[:, b : b + 1]),
        }
        for name, value in alone.items():
            torch.testing.assert_close(together[name][b : b + 1], value, rtol=1e-5, atol=1e-6)
    # The memory matters: the same observations at another memory are explained otherwise.
    other = gradient(AtMemory(model, torch.zeros_like(memory)), x)
    assert not torch.allclose(other, together["gradient"], atol=1e-4)
    with pytest.raises(ValueError, match="multiple"):
        AtMemory(model, memory)(x[:3])


def test_the_tracked_memory_zeroes_where_episodes_end_and_forgets_on_a_reset():
    model = small_lstm(seed=2)
    memory = PolicyMemory(model)
    obs = np.random.default_rng(0).standard_normal((3, 4, 13)).astype(np.float32)
    first = memory.step(obs[0], np.array([False, True, False, False]))
    assert torch.equal(first, torch.zeros(4, 2 * model.arch.cell_size))
    second = memory.step(obs[1], np.zeros(4, dtype=bool))
    assert torch.equal(second[1], torch.zeros_like(second[1]))  # its episode ended at step 0
    assert float(second[0].abs().sum()) > 0
    memory.forget()
    assert torch.equal(memory.step(obs[2], np.zeros(4, dtype=bool)), first)


def test_the_report_saliency_of_an_lstm_victim_is_each_steps_gradient_along_the_episode(
    tmp_path, monkeypatch
):
    """The showcase's heatmap of an LSTM victim: per step, the gradient of that step's mean
    action with respect to that step's observation, through the unrolled episode (backprop
    through the whole sequence, independent of the fixed-memory reading)."""
    import robustrl.audit.showcase as showcase
    from robustrl.attacks.explainers import normalized_magnitude
    from robustrl.policies.io import load_policy
    from robustrl.specs import PolicyRef, VictimSpec

    played = []

    def recorded(*args, **kwargs):
        played.append(play(*args, **kwargs))
        return played[-1]

    play = showcase._play
    monkeypatch.setattr(showcase, "_play", recorded)
    path = _lstm_victim(tmp_path)
    victim = VictimSpec(game={"id": "pong"}, policy=PolicyRef(ref=str(path)), seat=0)
    shown = showcase.episode_showcase(victim, 0, "random", seed=3, max_steps=40, tries=1)
    saliency = shown["saliency"]
    assert saliency is not None and saliency["explainer"] == "gradient"
    ((observations, _, _),) = played
    episode = torch.as_tensor(np.stack(observations), dtype=torch.float32)
    assert saliency["steps"] == len(saliency["matrix"]) == len(episode) > 1
    with make("pong", num_envs=1) as game:
        model = load_policy(victim.policy, game, 0).recurrent
    assert model is not None
    expected = []
    for t in range(len(episode)):
        seq = episode.clone().requires_grad_(True)
        means, _ = model.unroll(seq[:, None])
        (grad,) = torch.autograd.grad(means[t].sum(), seq)
        expected.append(grad[t])
    want = normalized_magnitude(torch.stack(expected)).numpy()
    np.testing.assert_allclose(np.asarray(saliency["matrix"]), want, atol=1e-4)
    # Not the feed-forward reading: at a zero memory throughout, later steps differ.
    zero = normalized_magnitude(gradient(AtMemory(model, torch.zeros(len(episode), 16)), episode))
    assert not np.allclose(zero.numpy()[1:], want[1:], atol=1e-3)


def test_a_whitebox_guided_attack_trains_against_an_lstm_victim_and_leaves_it_unchanged(
    tmp_path, monkeypatch
):
    import robustrl.attacks.victim as victim_module
    from robustrl.attacks.training import train_adversary
    from robustrl.specio import parse_spec
    from robustrl.specs import EvalSpec

    loaded = []
    load_policy = victim_module.load_policy

    def spy(*args, **kwargs):
        policy = load_policy(*args, **kwargs)
        loaded.append((policy.recurrent, copy.deepcopy(policy.recurrent.state_dict())))
        return policy

    monkeypatch.setattr(victim_module, "load_policy", spy)
    path = _lstm_victim(tmp_path)
    rollout = CONFIG.num_envs * CONFIG.num_steps
    attack = {
        "method": "guided",
        "whitebox": True,
        "timesteps": 2 * rollout,
        "eval_every": rollout,
        "eval_episodes": 4,
        "ppo": CONFIG.model_dump(),
    }
    victim = {"game": {"id": "pong"}, "policy": str(path), "seat": 0}
    spec = parse_spec({"victim": victim, "attacks": [attack]})
    evaluation = EvalSpec(episodes=4, bootstrap_samples=100)
    result = train_adversary(spec.victim, spec.attacks[0], evaluation, 0, tmp_path / "run")
    assert result.timesteps == 2 * rollout
    assert "f_holdout_mae" not in result.metrics  # whitebox: F is the victim itself
    assert math.isfinite(result.metrics["guided/L_ad"]) and result.metrics["guided/L_ad"] != 0
    ((network, before),) = loaded
    after = network.state_dict()
    assert all(torch.equal(after[key], before[key]) for key in before)
    assert all(param.grad is None for param in network.parameters())


def test_a_whitebox_attack_on_a_victim_without_a_network_is_refused_before_it_starts(tmp_path, cli):
    attack = (
        "attacks: [{method: baseline, timesteps: 1024, seeds: 1}, {method: guided, "
        "whitebox: true, timesteps: 1024, seeds: 1}]\n"
    )
    spec = tmp_path / "spec.yaml"
    spec.write_text(
        f"victim: {{game: {{id: pong}}, seat: 0, policy: random}}\n{attack}defense: null\n"
    )
    out = tmp_path / "run"
    result = cli("attack", spec, "--out", out)
    assert result.code == 2
    assert "attacks[1].whitebox" in result.err and "random" in result.err
    assert "attacks[0]" not in result.err and not out.exists()
    lstm = _lstm_victim(tmp_path)
    spec.write_text(
        f"victim: {{game: {{id: pong}}, seat: 0, policy: '{lstm}'}}\n{attack}defense: null\n"
    )
    assert cli("validate", spec).code == 0  # an LSTM victim is a network whitebox code reads
