"""Recurrent (LSTM) policies: the zoo's LSTMPolicy converted exactly, played with per-env memory."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from robustrl.errors import InputFileError, PolicyLoadError
from robustrl.policies.actor_critic import ActionSpec, Architecture
from robustrl.policies.card import PolicyCard, check_architecture
from robustrl.policies.recurrent import (
    LSTMActorCritic,
    LSTMArchitecture,
    RecurrentActor,
    lstm_parameters,
)

CLONE = Path(__file__).resolve().parents[1].parent / "shared/reference/multiagent-competition"
needs_clone = pytest.mark.skipif(
    not (CLONE / "agent-zoo").is_dir(),
    reason=f"the agent-zoo snapshot is not at {CLONE} (a clone of openai/multiagent-competition)",
)
SUMO_ANT = "agent-zoo/sumo/ants/agent_parameters-v2.pkl"
KICKER = "agent-zoo/kick-and-defend/kicker/agent1_parameters-v1.pkl"


def box(n: int, bound: float = 1.0) -> ActionSpec:
    return ActionSpec("box", (n,), (-bound,) * n, (bound,) * n)


# --------------------------------------------------------------------------------------------
# The conversion, against an independent NumPy forward pass of policy.py's LSTMPolicy
# --------------------------------------------------------------------------------------------


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


def lstm_policy_reference(
    flat: np.ndarray, obs_dim: int, act_dim: int, episode: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """LSTMPolicy (hiddens [128, 128], normalize=True) read straight off the flat vector and
    run in float64 over one episode (T, obs_dim): (means (T, act_dim), vpred (T,)).

    TensorFlow's BasicLSTMCell: gates = [x, h] @ kernel + bias split as i, j, f, o;
    c' = c * sigmoid(f + 1) + sigmoid(i) * tanh(j); h' = tanh(c') * sigmoid(o).
    tf.contrib.layers.fully_connected applies ReLU by default.
    """
    flat = flat.astype(np.float64)
    at = 0

    def take(*shape: int) -> np.ndarray:
        nonlocal at
        size = int(np.prod(shape))
        out = flat[at : at + size].reshape(shape)
        at += size
        return out

    ret_sum, ret_sumsq, ret_count = take(3)
    ob_sum, ob_sumsq, ob_count = take(obs_dim), take(obs_dim), take(1)[0]
    towers = []
    for out in (1, act_dim):
        towers.append(
            {
                "fc": (take(obs_dim, 128), take(128)),
                "kernel": take(256, 512),
                "bias": take(512),
                "out": (take(128, out), take(out)),
            }
        )
    take(1, act_dim)  # logstd
    assert at == flat.size
    mean = ob_sum / ob_count
    std = np.sqrt(np.maximum(ob_sumsq / ob_count - mean**2, 1e-2))
    ret_mean = ret_sum / ret_count
    ret_std = np.sqrt(max(ret_sumsq / ret_count - ret_mean**2, 1e-2))
    memory = [(np.zeros(128), np.zeros(128)) for _ in towers]
    outputs: list[list[np.ndarray]] = [[], []]
    for obs in episode.astype(np.float64):
        z = np.clip((obs - mean) / std, -5.0, 5.0)
        for k, tower in enumerate(towers):
            x = np.maximum(z @ tower["fc"][0] + tower["fc"][1], 0.0)
            c, h = memory[k]
            i, j, f, o = np.split(np.concatenate([x, h]) @ tower["kernel"] + tower["bias"], 4)
            c = c * _sigmoid(f + 1.0) + _sigmoid(i) * np.tanh(j)
            h = np.tanh(c) * _sigmoid(o)
            memory[k] = (c, h)
            outputs[k].append(h @ tower["out"][0] + tower["out"][1])
    values = np.array(outputs[0])[:, 0] * ret_std + ret_mean
    return np.array(outputs[1]), values


@needs_clone
@pytest.mark.parametrize(
    ("rel", "obs_dim", "act_dim"), [(SUMO_ANT, 137, 8), (KICKER, 384, 17)], ids=["sumo", "kick"]
)
def test_the_converted_lstm_matches_the_numpy_reference(rel, obs_dim, act_dim):
    from robustrl.policies.gym_compete import convert_lstm, read_flat_vector

    flat = read_flat_vector(CLONE / rel)
    model = convert_lstm(flat, obs_dim, box(act_dim))
    count = flat[3 + 2 * obs_dim]
    mean = flat[3 : 3 + obs_dim] / count
    std = np.sqrt(np.maximum(flat[3 + obs_dim : 3 + 2 * obs_dim] / count - mean**2, 1e-2))
    rng = np.random.default_rng(1)
    episode = (mean + std * rng.normal(0, 1.5, (40, obs_dim))).astype(np.float32)
    ref_means, ref_values = lstm_policy_reference(flat, obs_dim, act_dim, episode)
    with torch.no_grad():
        means, values = model.double().unroll(torch.from_numpy(episode.astype(np.float64))[:, None])
    # The network in float64 against the reference in float64: what differs is the float32
    # rounding of the filters' statistics and of the folded forget bias (as TensorFlow kept
    # them), ~1e-7; a gate in the wrong place or a transposed kernel differs by ~1e-1.
    np.testing.assert_allclose(means[:, 0].numpy(), ref_means, rtol=0, atol=1e-6)
    # The value in the units the network computes it (standardized returns): the return
    # filter's std (hundreds) scales the float32 rounding of the folded value layer up.
    ret_mean = flat[0] / flat[2]
    ret_std = np.sqrt(max(flat[1] / flat[2] - ret_mean**2, 1e-2))
    assert ret_std > 100
    np.testing.assert_allclose(values[:, 0].numpy() / ret_std, ref_values / ret_std, atol=1e-5)
    # The memory matters: the same observation later in the episode gives another action.
    repeated = np.repeat(episode[:1], 10, axis=0)
    again, _ = lstm_policy_reference(flat, obs_dim, act_dim, repeated)
    assert np.abs(again[-1] - again[0]).max() > 1e-3
    assert ref_means.std(0).min() > 1e-3  # and the reference is not trivially satisfied


@needs_clone
def test_a_vector_whose_filters_disagree_is_refused_naming_the_file(tmp_path, monkeypatch):
    from robustrl.policies import gym_compete
    from robustrl.policies.gym_compete import ZooFile, _convert, identify, read_flat_vector

    flat = read_flat_vector(CLONE / SUMO_ANT)
    flat = np.concatenate([flat[2:3], flat[:2], flat[3:]])  # the return filter's count moved
    zf = identify(SUMO_ANT)
    assert isinstance(zf, ZooFile)
    with pytest.raises(InputFileError, match=r"agent_parameters-v2.pkl: the observation and retu"):
        _convert(CLONE / SUMO_ANT, zf, flat, 137, box(8))
    with pytest.raises(InputFileError, match=r"299,942 values, but the LSTMPolicy of sumo-ants"):
        _convert(CLONE / SUMO_ANT, zf, flat[:-1], 137, box(8))
    assert gym_compete.layout_size(gym_compete.lstm_layout(137, 8)) == 299_943


# --------------------------------------------------------------------------------------------
# Playing: one memory per environment, zeroed where an episode ended
# --------------------------------------------------------------------------------------------


def small_lstm(obs_dim: int = 6, act: int = 3, seed: int = 0) -> LSTMActorCritic:
    torch.manual_seed(seed)
    model = LSTMActorCritic(LSTMArchitecture(obs_dim, box(act), hidden_sizes=(16, 8)))
    with torch.no_grad():
        for p in model.parameters():
            p.normal_(0, 0.5)
    return model


def test_the_actor_keeps_one_memory_per_environment_and_zeroes_it_at_episode_ends():
    model = small_lstm()
    actor = RecurrentActor(model)
    rng = np.random.default_rng(0)
    steps = rng.normal(size=(6, 3, 6)).astype(np.float32)
    first = [actor.act(obs) for obs in steps[:3]]
    actor.episodes_ended(np.array([False, True, False]))
    rest = [actor.act(obs) for obs in steps[3:]]
    got = np.stack(first + rest)  # (6, 3, act)
    with torch.no_grad():
        whole, _ = model.unroll(torch.from_numpy(steps))
        restarted, _ = model.unroll(torch.from_numpy(steps[3:]))
    np.testing.assert_allclose(got[:, [0, 2]], whole[:, [0, 2]].numpy(), atol=1e-6)
    np.testing.assert_allclose(got[:3, 1], whole[:3, 1].numpy(), atol=1e-6)
    np.testing.assert_allclose(got[3:, 1], restarted[:, 1].numpy(), atol=1e-6)
    assert np.abs(got[3:, 1] - whole[3:, 1].numpy()).max() > 1e-3  # the reset changed it
    with pytest.raises(ValueError, match="2 flags for 3 environments"):
        actor.episodes_ended(np.array([True, False]))
    # Another number of environments is a new game: every memory starts from zero.
    fresh = actor.act(steps[0, :2])
    np.testing.assert_allclose(fresh, whole[0, :2].numpy(), atol=1e-6)


def test_sampling_is_seeded_by_torch_and_centred_on_the_mean():
    actor = RecurrentActor(small_lstm())
    obs = np.zeros((2000, 6), np.float32)
    torch.manual_seed(3)
    a = actor.act(obs, deterministic=False)
    actor.episodes_ended(np.ones(2000, bool))
    torch.manual_seed(3)
    b = actor.act(obs, deterministic=False)
    np.testing.assert_array_equal(a, b)
    actor.episodes_ended(np.ones(2000, bool))
    mean = actor.act(obs)
    assert np.abs(a.mean(0) - mean[0]).max() < 0.1
    np.testing.assert_allclose(a.std(0), np.exp(actor.module.log_std.detach().numpy()), rtol=0.1)


def test_cards_say_lstm_and_only_the_acting_loader_takes_them(tmp_path):
    from robustrl.games import make
    from robustrl.policies.io import load_policy, load_safetensors, save_policy

    with make("you_shall_not_pass", num_envs=2) as game:
        model = small_lstm(obs_dim=72, act=8)
        card = PolicyCard.of(model, game={"id": "you_shall_not_pass"}, seat=1,
                             observation_shape=[72])  # fmt: skip
        path = save_policy(model, tmp_path / "lstm.safetensors", card)
        arch = json.loads(path.with_suffix(".json").read_text())["architecture"]
        assert arch["kind"] == "lstm" and arch["hidden_sizes"] == [16, 8]
        loaded = load_policy(str(path), game, 1)
        assert loaded.module is None  # no whitebox access: it is not a feed-forward network
        assert loaded.actor.per_episode  # type: ignore[attr-defined]
        obs = np.random.default_rng(0).normal(size=(2, 72)).astype(np.float32)
        with torch.no_grad():
            mean, _ = model.policy_step(torch.from_numpy(obs), model.initial_state(2))
        np.testing.assert_allclose(loaded.actor.act(obs), mean.numpy(), atol=1e-6)
        with pytest.raises(PolicyLoadError, match=r"a recurrent \(LSTM\) policy: it plays"):
            load_safetensors(path)
        with pytest.raises(PolicyLoadError, match=r"describes a 'lstm' network"):
            Architecture.from_dict(arch)
    fits = r"takes 72-dim observations, but seat 1 of 'sumo' gives 73"
    with make("sumo", num_envs=1) as other, pytest.raises(PolicyLoadError, match=fits):
        load_policy(str(path), other, 1)


def test_lstm_card_bounds_count_the_cell():
    arch = LSTMArchitecture(137, box(8)).to_dict()
    check_architecture(arch)
    counted = sum(p.numel() for p in LSTMActorCritic(LSTMArchitecture(137, box(8))).parameters())
    assert lstm_parameters(137, [128, 128], 8, True) == counted
    with pytest.raises(ValueError, match=r"architecture\.kind: must be mlp or lstm"):
        check_architecture({**arch, "kind": "gru"})
    with pytest.raises(ValueError, match="parameters, more than robustrl builds"):
        check_architecture({**arch, "hidden_sizes": [8, 8192]})  # a 268M-weight cell


def test_a_recurrent_victim_plays_whole_matches_episode_by_episode(tmp_path):
    """In a match (environments ending at different steps), every environment's actions are
    the network's over that environment's own episode from a zero memory."""
    from robustrl.evaluation.matches import play_match
    from robustrl.games import make
    from robustrl.games.scripted import scripted_player
    from robustrl.policies.actor import ScriptedActor

    model = small_lstm(obs_dim=72, act=8, seed=4)

    class Recording(RecurrentActor):
        def __init__(self, module: LSTMActorCritic) -> None:
            super().__init__(module)
            self.log: list[tuple[np.ndarray, np.ndarray]] = []
            self.ends: list[np.ndarray] = []

        def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
            action = super().act(obs, deterministic)
            self.log.append((obs.copy(), action.copy()))
            return action

        def episodes_ended(self, done: np.ndarray) -> None:
            self.ends.append(np.asarray(done).copy())
            super().episodes_ended(done)

    with make("you_shall_not_pass", num_envs=3, seed=0) as game:
        actor = Recording(model)
        opponent = ScriptedActor(scripted_player("random", game, 0, seed=0))
        result = play_match(game, 1, actor, opponent, episodes=5, seed=0)
    assert result.episodes == 5
    ends = np.stack(actor.ends)
    assert ends.any() and len({tuple(np.flatnonzero(col)) for col in ends.T}) > 1
    for env in range(3):
        start = 0
        for t in [*np.flatnonzero(ends[:, env]).tolist(), len(ends) - 1]:
            if t < start:
                continue  # the match ended with this environment's episode
            episode = np.stack([actor.log[k][0][env] for k in range(start, t + 1)])
            with torch.no_grad():
                means, _ = model.unroll(torch.from_numpy(episode)[:, None])
            played = np.stack([actor.log[k][1][env] for k in range(start, t + 1)])
            np.testing.assert_allclose(played, means[:, 0].numpy(), atol=1e-5)
            start = t + 1


def test_a_match_between_training_steps_leaves_the_training_memory_as_it_was(tmp_path):
    """A learning curve's evaluation plays the very victim the trainer plays: the victim's
    memory of the training episodes must come back unchanged (through the guard and the
    attack's victim handle), and the match itself starts from an empty memory."""
    from robustrl.attacks.victim import load_victim
    from robustrl.evaluation.matches import play_match
    from robustrl.games import make
    from robustrl.games.scripted import scripted_player
    from robustrl.policies.actor import ScriptedActor
    from robustrl.policies.io import save_policy
    from robustrl.specs import VictimSpec

    model = small_lstm(obs_dim=72, act=8, seed=2)
    card = PolicyCard.of(model, game={"id": "you_shall_not_pass"}, seat=1, observation_shape=[72])
    path = save_policy(model, tmp_path / "lstm.safetensors", card)
    spec = VictimSpec.model_validate(
        {"game": {"id": "you_shall_not_pass"}, "seat": 1, "policy": str(path)}
    )
    rng = np.random.default_rng(5)
    steps = rng.normal(size=(6, 4, 72)).astype(np.float32)
    with make("you_shall_not_pass", num_envs=4, seed=0) as game:
        handle = load_victim(spec, game)
        inner = handle._act.__self__.actor  # the RecurrentActor behind guard and handle
        assert isinstance(inner, RecurrentActor)
        before = [handle.act(obs) for obs in steps[:3]]
        with make("you_shall_not_pass", num_envs=4, seed=1) as other:
            opponent = ScriptedActor(scripted_player("random", other, 0, seed=0))
            play_match(other, 1, handle, opponent, episodes=4, seed=7)
        after = [handle.act(obs) for obs in steps[3:]]
    with torch.no_grad():
        whole, _ = model.unroll(torch.from_numpy(steps))
    np.testing.assert_allclose(np.stack(before + after), whole.numpy(), atol=1e-5)
    assert inner.state is not None and inner.state[0].shape == (4, 8)


def test_a_resumed_attack_on_a_recurrent_victim_equals_an_uninterrupted_one(resume_check):
    """The trainer resets the game at every checkpoint boundary, and the victim's memory with
    it (OpponentPool.forget): a run stopped after a checkpoint and resumed with a fresh victim
    trains the same adversary as one that never stopped. Without the reset at the boundaries
    the uninterrupted run carries the victim's memory across them and the resumed one starts
    it afresh, so the two adversaries differ."""
    from robustrl.rl.opponents import OpponentPool

    def no_reset(monkeypatch) -> None:
        monkeypatch.setattr(OpponentPool, "forget", lambda self: None)

    resume_check(lambda game, cfg: RecurrentActor(small_lstm(obs_dim=13, act=2, seed=1)), no_reset)
