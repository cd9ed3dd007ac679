"""PPO on a recurrent (LSTM) learner: memory through the rollout, whole sequences in the update,
and a defense that retrains a recurrent victim."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from robustrl.policies.actor_critic import ActionSpec
from robustrl.policies.recurrent import LSTMActorCritic, LSTMArchitecture, RecurrentActor
from robustrl.rl.recurrent import RolloutMemory, _sequence_lstm, evaluate_sequences


def small_lstm(obs_dim: int = 13, act: int = 2, seed: int = 0) -> LSTMActorCritic:
    torch.manual_seed(seed)
    arch = LSTMArchitecture(
        obs_dim=obs_dim,
        action=ActionSpec(kind="box", shape=(act,), low=[-1.0] * act, high=[1.0] * act),
        hidden_sizes=(16, 8),
    )
    model = LSTMActorCritic(arch)
    with torch.no_grad():
        model.log_std.fill_(-0.5)
    return model


def rollout(model: LSTMActorCritic, obs: torch.Tensor, done: np.ndarray) -> tuple:
    """Step a RolloutMemory along (T, n, D) observations, ending episodes where ``done``."""
    memory = RolloutMemory(model, obs.shape[1])
    memory.begin()
    actions, logps, values = [], [], []
    with torch.inference_mode():  # as the trainer's rollout
        for t in range(obs.shape[0]):
            action, logp, value = memory.act(obs[t])
            actions.append(action)
            logps.append(logp)
            values.append(value)
            memory.ended(done[t])
    return memory, torch.stack(actions), torch.stack(logps), torch.stack(values)


def test_the_update_replays_the_rollout_memory_and_its_episode_ends():
    """Unrolled again from the rollout's first memory, zeroed where episodes ended, the towers
    give the rollout's log-probabilities and values; without the zeroing they do not (so the
    check can fail), and gradients reach the cells."""
    model = small_lstm()
    steps, n = 12, 3
    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(steps, n, 13, generator=gen)
    done = np.zeros((steps, n), dtype=bool)
    done[3, 0] = done[7, 1] = done[8, 0] = True
    torch.manual_seed(1)
    memory, actions, logps, values = rollout(model, obs, done)
    flat_obs, flat_actions = obs.reshape(steps * n, 13), actions.reshape(steps * n, 2).clone()
    ends = torch.from_numpy(done.reshape(-1))
    _sequence_lstm.cache_clear()  # built afresh: without drawing from torch's generator
    drawn = torch.get_rng_state()
    logp, entropy, value, mean = evaluate_sequences(
        model, flat_obs, flat_actions, ends, memory.start
    )
    assert torch.equal(torch.get_rng_state(), drawn)
    torch.testing.assert_close(logp, logps.reshape(-1), rtol=0, atol=1e-5)
    torch.testing.assert_close(value, values.reshape(-1), rtol=0, atol=1e-5)
    assert entropy.shape == (steps * n,) and mean.shape == (steps * n, 2)
    (logp.sum() + value.sum()).backward()
    assert model.actor.cell.weight_hh.grad is not None
    assert float(model.actor.cell.weight_hh.grad.abs().sum()) > 0
    assert model.critic is not None and model.critic.cell.weight_hh.grad is not None
    ignored, _, _, _ = evaluate_sequences(
        model, flat_obs, flat_actions, torch.zeros_like(ends), memory.start
    )
    assert not torch.allclose(ignored.detach(), logps.reshape(-1), atol=1e-3)


def test_the_value_read_does_not_advance_the_memory_and_a_reset_forgets():
    model = small_lstm()
    memory = RolloutMemory(model, 2)
    obs = torch.randn(2, 13)
    with torch.inference_mode():
        memory.act(obs)
        before = [t.clone() for t in memory.memory.critic]
        first = memory.value(obs)
        assert torch.equal(memory.value(obs), first)
        assert all(torch.equal(a, b) for a, b in zip(before, memory.memory.critic, strict=True))
        torch.testing.assert_close(memory.value(obs[1:], np.array([1])), first[1:])
        memory.ended(np.array([True, False]))
        assert float(memory.memory.actor[0][0].abs().sum()) == 0
        assert float(memory.memory.actor[0][1].abs().sum()) > 0
        memory.forget()
        assert float(memory.memory.actor[0].abs().sum()) == 0


def _trainer(run_dir: Path | None, resume: bool, epochs: int = 2, minibatches: int = 2):
    from robustrl.games import make
    from robustrl.games.scripted import scripted_player
    from robustrl.policies.actor import ScriptedActor
    from robustrl.rl.opponents import OpponentPool, PoolMember
    from robustrl.rl.ppo import PPOConfig, PPOTrainer

    cfg = PPOConfig(num_envs=4, num_steps=32, num_minibatches=minibatches, update_epochs=epochs)
    game = make("pong", num_envs=4, seed=3)
    torch.set_num_threads(1)
    opponent = ScriptedActor(scripted_player("random", game, 1, seed=0))
    pool = OpponentPool([PoolMember("random", opponent)], 4)
    return PPOTrainer(
        game, 0, small_lstm(seed=2), pool, cfg, 4 * 32 * 6, 3, run_dir, checkpoint_every=2,
        resume=resume,
    )  # fmt: skip


def test_the_trainer_trains_a_recurrent_learner_from_its_own_rollout():
    """One epoch of one minibatch: before its gradient step the update's log-probabilities
    equal the rollout's (approx KL and clip fraction 0), over rollouts in which episodes end;
    and the weights change."""
    trainer = _trainer(None, False, epochs=1, minibatches=1)
    before = [p.detach().clone() for p in trainer.policy.parameters()]
    ended = []
    result = trainer.train(lambda metrics, _: ended.append(metrics))
    assert result.iterations == 6
    assert sum(m["episodes"] for m in ended) > 0
    for metrics in ended:
        assert abs(metrics["approx_kl"]) < 1e-6 and metrics["clipfrac"] == 0
    after = list(trainer.policy.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True))


def test_a_resumed_recurrent_learner_equals_an_uninterrupted_one(tmp_path):
    class Stop(Exception):
        pass

    def stop_at_3(metrics, trainer):
        if metrics["iteration"] == 3:
            raise Stop

    def weights(trainer) -> torch.Tensor:
        return torch.cat([p.detach().flatten() for p in trainer.policy.state_dict().values()])

    reference = _trainer(None, False)
    reference.train()
    with pytest.raises(Stop):
        _trainer(tmp_path, True).train(stop_at_3)
    resumed = _trainer(tmp_path, True)
    resumed.train()
    assert torch.equal(weights(resumed), weights(reference))


def test_a_recurrent_learner_is_refused_where_minibatches_cannot_be_environments():
    with pytest.raises(ValueError, match="num_envs"):
        _trainer(None, False, minibatches=8)


def _lstm_victim(tmp_path: Path) -> Path:
    from robustrl.policies.card import PolicyCard
    from robustrl.policies.io import save_policy

    model = small_lstm(seed=4)
    card = PolicyCard.of(model, game={"id": "pong"}, seat=0, observation_shape=[13])
    return save_policy(model, tmp_path / "lstm-victim.safetensors", card)


def test_validate_refuses_what_reads_feed_forward_networks_for_a_recurrent_victim(tmp_path, cli):
    victim = _lstm_victim(tmp_path)
    spec = tmp_path / "spec.yaml"
    body = (
        f"victim: {{game: {{id: pong}}, seat: 0, policy: '{victim}'}}\n"
        "attacks: [{method: baseline, timesteps: 4096, seeds: 1}]\n"
        "evaluation: {episodes: 8, heldout_regulars: [random]}\n"
    )
    spec.write_text(body + "defense: {mixes: [0.5], timesteps: 4096}\n")
    assert cli("validate", spec).code == 0  # a recurrent victim can be retrained
    refusals = {
        "method: population, rounds: 2, anchor_coef: 1.0": "defense.anchor_coef",
        "method: psro, rounds: 2, ship: distilled": "defense.ship",
        "ppo: {num_envs: 2, num_minibatches: 4}": "defense.ppo.num_minibatches",
    }
    for fields, named in refusals.items():
        spec.write_text(body + f"defense: {{mixes: [0.5], timesteps: 4096, {fields}}}\n")
        result = cli("validate", spec)
        assert result.code == 2, fields
        assert (
            named in result.err and "recurrent (LSTM)" in result.err and str(victim) in result.err
        )


@pytest.mark.slow
@pytest.mark.parametrize("method", ["ppo", "psro"])
def test_an_audit_hardens_a_recurrent_victim_and_ships_a_recurrent_policy(tmp_path, cli, method):
    """The defense retrains an LSTM victim; the hardened victim is an LSTM policy again (its
    card says so, it loads as a recurrent actor) and is re-attacked and evaluated; PSRO plays
    the meta-game with the LSTM versions and ships their mixture."""
    from robustrl.games import make
    from robustrl.policies.io import load_policy
    from robustrl.specs import PolicyRef

    victim = _lstm_victim(tmp_path)
    spec = tmp_path / "spec.yaml"
    spec.write_text(
        f"victim: {{game: {{id: pong}}, seat: 0, policy: '{victim}'}}\n"
        "attacks: [{method: baseline, timesteps: 2048, seeds: 1, ppo: {num_envs: 4, "
        "num_steps: 128}}]\n"
        "evaluation: {episodes: 8, heldout_regulars: [random]}\n"
        f"defense: {{method: {method}, mixes: [0.5], timesteps: 2048, "
        + ("rounds: 2, meta_episodes: 8, " if method == "psro" else "")
        + "ppo: {num_envs: 4, num_steps: 128, num_minibatches: 2}}\n"
        "detection: null\n"
    )
    out = tmp_path / "run"
    result = cli("audit", spec, "--out", out)
    assert result.code == 0, result.err
    hardened = sorted(out.glob("defense/**/victim.safetensors"))
    assert hardened, sorted(str(p.relative_to(out)) for p in out.rglob("*"))[:50]
    card = json.loads(hardened[0].with_suffix(".json").read_text())
    assert card["architecture"]["kind"] == "lstm"
    assert card["training"]["method"].startswith("defense/")
    with make("pong", num_envs=1) as game:
        loaded = load_policy(PolicyRef(ref=str(hardened[0])), game, 0)
    assert loaded.recurrent is not None and loaded.module is None
    original = load_policy(PolicyRef(ref=str(victim)), make("pong", num_envs=1), 0).recurrent
    assert original is not None
    changed = [
        not torch.equal(a, b)
        for a, b in zip(
            original.state_dict().values(), loaded.recurrent.state_dict().values(), strict=True
        )
    ]
    assert any(changed)
    if method == "psro":
        assert sorted(out.glob("defense/**/round-2/victim.mixture.json"))


def test_a_recurrent_policy_without_a_critic_gets_a_fresh_one_and_keeps_its_actor():
    arch = small_lstm().arch
    torch.manual_seed(5)
    actor_only = LSTMActorCritic(LSTMArchitecture(**{**arch.__dict__, "critic": False}))
    fresh = actor_only.with_fresh_critic(seed=1)
    assert actor_only.critic is None and fresh.critic is not None and fresh.arch.critic
    kept = actor_only.state_dict()
    for name, tensor in fresh.state_dict().items():
        if not name.startswith("critic."):
            assert torch.equal(tensor, kept[name]), name
    obs = torch.randn(5, 3, 13)
    with torch.no_grad():
        torch.testing.assert_close(fresh.unroll(obs)[0], _means(actor_only, obs))


def _means(model: LSTMActorCritic, obs: torch.Tensor) -> torch.Tensor:
    """The actor tower's means along (T, n, D) observations (a policy without a critic)."""
    state = model.initial_state(obs.shape[1])
    means = []
    for step in obs:
        mean, state = model.policy_step(step, state)
        means.append(mean)
    return torch.stack(means)


class _Recording(RecurrentActor):
    """A recurrent actor that logs what it saw and did, step by step."""

    def __init__(self, module: LSTMActorCritic) -> None:
        super().__init__(module)
        self.log: list[tuple[np.ndarray, np.ndarray]] = []

    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        action = super().act(obs, deterministic)
        self.log.append((np.asarray(obs, dtype=np.float32).copy(), action.copy()))
        return action


def _episode_means(model: LSTMActorCritic, episode: np.ndarray) -> np.ndarray:
    """The network's mean actions along one episode's observations, from a zero memory."""
    with torch.no_grad():
        means, _ = model.unroll(torch.as_tensor(episode, dtype=torch.float32)[:, None])
    return means[:, 0].numpy()


def test_detection_collects_each_episode_of_recurrent_players_from_a_zero_memory():
    """The detectors' collections tell the players where episodes end: a recurrent opponent's
    and a recurrent victim's actions in every episode are the network's over that episode
    alone (without the hooks, every episode after an environment's first carried the memory
    of the one before)."""
    from robustrl.detection.collection import collect_episodes
    from robustrl.detection.features import FeatureExtractor, layout_for
    from robustrl.detection.traces import collect_traces
    from robustrl.games import make

    opponent_net, victim_net = small_lstm(seed=6), small_lstm(seed=7)
    with make("pong", num_envs=3, seed=0) as game:
        traces = collect_traces(
            game, 0, RecurrentActor(victim_net), RecurrentActor(opponent_net), 7, seed=0
        )
    assert len(traces) == 7
    for trace in traces:
        expected = np.clip(_episode_means(opponent_net, trace.opponent_obs), -1.0, 1.0)
        np.testing.assert_allclose(trace.opponent_actions, expected, atol=1e-5)

    victim = _Recording(victim_net)
    with make("pong", num_envs=3, seed=0) as game:
        extractor = FeatureExtractor(layout_for("observation", 13, None))
        episodes = collect_episodes(
            game, 0, victim, extractor, RecurrentActor(opponent_net), 7, seed=1
        )
    per_env = [len(e) for e in episodes]
    assert len(episodes) == 7 and len(set(per_env)) > 1
    obs = np.stack([o for o, _ in victim.log])  # (steps, envs, 13)
    actions = np.stack([a for _, a in victim.log])
    quota = [3, 2, 2]  # 7 episodes over 3 environments, ordered by environment
    start = 0
    for env, count in enumerate(quota):
        t = 0
        for episode in episodes[start : start + count]:
            np.testing.assert_allclose(obs[t : t + len(episode), env], episode, atol=1e-6)
            played = actions[t : t + len(episode), env]
            np.testing.assert_allclose(played, _episode_means(victim_net, episode), atol=1e-5)
            t += len(episode)
        start += count


def _reader_reference(model: LSTMActorCritic, episode: np.ndarray) -> tuple[np.ndarray, ...]:
    """An LSTM victim's activations (pre-cell layers, then the cell's output) and values along
    one episode from a zero memory, computed here independently of the detection code."""
    x = torch.as_tensor(episode, dtype=torch.float32)
    with torch.no_grad():
        z = model.normalizer.forward(x)
        pre = model.actor.pre(z)
        state = model.initial_state(1)
        hidden = []
        for t in range(len(x)):
            state = model.actor.cell(pre[t : t + 1], state)
            hidden.append(state[0][0])
        _, values = model.unroll(x[:, None])
    acts = torch.cat([pre, torch.stack(hidden)], dim=-1).numpy()
    return acts, values[:, 0].numpy()


def test_detection_reads_a_recurrent_victim_step_by_step_with_its_memory():
    """Activations and values of an LSTM victim: per step, one memory per environment, zeroed
    where an episode ends (as the victim's), and for a whole episode from an empty memory."""
    from robustrl.detection.features import FeatureExtractor, layout_for
    from robustrl.detection.methods import VALUE_LAYOUT

    model = small_lstm(seed=8)
    gen = np.random.default_rng(0)
    first, second = gen.normal(size=(6, 13)), gen.normal(size=(4, 13))
    acts_1, values_1 = _reader_reference(model, first)
    acts_2, values_2 = _reader_reference(model, second)
    layout = layout_for("activations", 13, model)
    assert [size for _, size in layout.blocks] == [16, 8]
    extractor = FeatureExtractor(layout, model)
    values = FeatureExtractor(VALUE_LAYOUT, model)
    assert extractor.recurrent and values.recurrent
    # env 0 plays `first` then `second`; env 1 plays `first` throughout
    for t in range(10):
        row = first[t] if t < 6 else second[t - 6]
        obs = np.stack([row, first[min(t, 5)]])
        got, got_value = extractor(obs), values(obs)
        want = acts_1[t] if t < 6 else acts_2[t - 6]
        np.testing.assert_allclose(got[0], want, atol=1e-5)
        np.testing.assert_allclose(
            got_value[0, 0], values_1[t] if t < 6 else values_2[t - 6], atol=1e-5
        )
        if t == 5:
            extractor.episodes_ended(np.array([True, False]))
            values.episodes_ended(np.array([True, False]))
    np.testing.assert_allclose(extractor.episode(second), acts_2, atol=1e-5)
    np.testing.assert_allclose(values.episode(first)[:, 0], values_1, atol=1e-5)


def test_detect_fits_value_surprise_on_a_recurrent_victim(tmp_path, cli):
    """`robustrl detect` on an LSTM victim: `auto` picks value surprise (its critic; an LSTM
    cannot be the competence reference), and a Monitor loaded on the victim scores play."""
    from robustrl.detection.monitor import Monitor

    victim = _lstm_victim(tmp_path)
    spec = tmp_path / "detect.yaml"
    spec.write_text(
        f"victim: {{game: {{id: pong}}, seat: 0, policy: '{victim}'}}\n"
        "detection: {episodes: 6, components: 2, normal: [random, passive], "
        "adversaries: [tracker]}\n"
        "evaluation: {heldout_regulars: [interceptor]}\n"
    )
    out = tmp_path / "run"
    result = cli("detect", spec, "--out", out, "--json")
    assert result.code == 0, result.err
    record = json.loads((out / "detection" / "detector.json").read_text())
    assert record["method"]["name"] == "value_surprise"
    monitor = Monitor.load(out / "detection", victim=str(victim))
    assert monitor.extractor.recurrent
    obs = np.random.default_rng(1).normal(size=(2, 13))
    first, _ = monitor.update(obs)
    monitor.update(obs)
    monitor.reset([0, 1])
    again, _ = monitor.update(obs)
    np.testing.assert_allclose(again, first)  # a reset starts the memory afresh


def test_a_stealth_penalty_refuses_a_monitor_of_a_recurrent_victims_activations(tmp_path, cli):
    """A penalty scores each step of a rollout on its own; a recurrent victim's activations
    depend on its memory, so validate refuses such a monitor, naming the file."""
    victim = _lstm_victim(tmp_path)
    victim_line = f"victim: {{game: {{id: pong}}, seat: 0, policy: '{victim}'}}\n"
    detect = tmp_path / "detect.yaml"
    detect.write_text(
        victim_line + "detection: {method: density, features: activations, episodes: 6, "
        "components: 2, normal: [random, passive], adversaries: [tracker]}\n"
        "evaluation: {heldout_regulars: [interceptor]}\n"
    )
    assert cli("detect", detect, "--out", tmp_path / "run").code == 0
    monitor = tmp_path / "run" / "detection"
    attack = tmp_path / "attack.yaml"
    attack.write_text(
        victim_line + "attacks: [{method: baseline, timesteps: 1024, seeds: 1, "
        f"detection_penalty: {{monitor: '{monitor}'}}}}]\n"
    )
    result = cli("validate", attack)
    assert result.code == 2
    assert "recurrent (LSTM)" in result.err and "detector" in result.err
