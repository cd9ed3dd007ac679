"""Action masks through the stack: masked policies, scripted players, and GAE over own turns."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium import spaces

from robustrl.errors import PolicyLoadError
from robustrl.games.base import ObsLayout
from robustrl.games.scripted import PassivePlayer, RandomPlayer
from robustrl.policies.actor_critic import (
    ActionSpec,
    ActorCritic,
    Architecture,
    mask_logits,
    mask_range,
)
from robustrl.rl.gae import compute_gae, compute_turn_gae

N_ACTIONS = 5
FEATURES = 3  # board features before the mask


def masked_policy(seed: int = 0) -> ActorCritic:
    torch.manual_seed(seed)
    arch = Architecture(
        FEATURES + N_ACTIONS,
        ActionSpec("discrete", n=N_ACTIONS),
        (16,),
        action_mask=(FEATURES, FEATURES + N_ACTIONS),
    )
    return ActorCritic(arch)


def observations(rows: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Random boards with random legal-move masks (at least one legal move per row)."""
    rng = np.random.default_rng(seed)
    board = rng.normal(size=(rows, FEATURES)).astype(np.float32)
    legal = rng.random((rows, N_ACTIONS)) < 0.4
    legal[np.arange(rows), rng.integers(0, N_ACTIONS, rows)] = True
    obs = np.concatenate([board, legal.astype(np.float32)], axis=1)
    return torch.as_tensor(obs), torch.as_tensor(legal)


def test_mask_logits_zero_probability_and_untouched_empty_rows() -> None:
    logits = torch.randn(3, 4)
    mask = torch.tensor([[1, 0, 1, 0], [0, 0, 0, 0], [0, 0, 0, 1]], dtype=torch.float32)
    out = mask_logits(logits, mask)
    probs = out.softmax(-1)
    assert probs[0, 1] == 0 and probs[0, 3] == 0
    assert torch.equal(out[1], logits[1])  # nothing legal: the seat not to move, unmasked
    assert probs[2, 3] == 1
    # The entropy over the masked logits is the entropy over the legal moves alone.
    logp = out - out.logsumexp(-1, keepdim=True)
    entropy = -(logp.exp() * logp).sum(-1)
    legal = logits[0, [0, 2]]
    lp = legal - legal.logsumexp(-1)
    assert torch.isfinite(entropy).all()
    assert torch.allclose(entropy[0], -(lp.exp() * lp).sum())


def test_masked_policy_never_samples_an_illegal_move() -> None:
    policy = masked_policy()
    obs, legal = observations(4096)
    with torch.inference_mode():
        for _ in range(5):
            action, logp, _ = policy.act(obs)
            assert legal[torch.arange(len(obs)), action].all()
            assert torch.isfinite(logp).all()
            sampled, _ = policy.sample(obs)
            assert legal[torch.arange(len(obs)), sampled].all()
        mode = policy.mean_action(obs)
        assert legal[torch.arange(len(obs)), mode].all()
        assert legal[torch.arange(len(obs)), policy(obs)].all()
    # The update's log-probabilities and entropy agree with the masked distribution.
    action, _, _ = policy.act(obs)
    logp, entropy, _ = policy.evaluate(obs, action)
    dist = torch.distributions.Categorical(logits=policy.head(obs))
    assert torch.allclose(logp, dist.log_prob(action), atol=1e-6)
    assert torch.allclose(entropy, dist.entropy(), atol=1e-5)
    assert (dist.probs[~legal] == 0).all()


def test_masked_architecture_round_trips_and_checks_its_slice() -> None:
    policy = masked_policy()
    data = policy.arch.to_dict()
    assert data["action_mask"] == [FEATURES, FEATURES + N_ACTIONS]
    assert Architecture.from_dict(data) == policy.arch
    unmasked = Architecture(4, ActionSpec("discrete", n=2)).to_dict()
    assert "action_mask" not in unmasked  # cards of unmasked policies are unchanged
    with pytest.raises(PolicyLoadError, match="needs a Discrete action of as many"):
        Architecture(8, ActionSpec("discrete", n=4), action_mask=(3, 8))
    with pytest.raises(PolicyLoadError, match="outside"):
        Architecture(6, ActionSpec("discrete", n=5), action_mask=(3, 8))
    with pytest.raises(PolicyLoadError, match="needs a Discrete"):
        Architecture(6, ActionSpec("box", (2,), (-1.0,) * 2, (1.0,) * 2), action_mask=(4, 6))


def test_mask_range_reads_the_layout() -> None:
    layout = ObsLayout.from_sizes(board=FEATURES, action_mask=N_ACTIONS)
    assert mask_range(layout, spaces.Discrete(N_ACTIONS)) == (FEATURES, FEATURES + N_ACTIONS)
    assert mask_range(ObsLayout.from_sizes(all=8), spaces.Discrete(N_ACTIONS)) is None
    assert mask_range(layout, spaces.Box(-1, 1, (2,))) is None


def test_torchscript_export_keeps_the_mask(tmp_path) -> None:
    from robustrl.policies.io import export_torchscript

    policy = masked_policy(3)
    path = export_torchscript(policy, tmp_path / "p.pt")
    module = torch.jit.load(str(path))
    obs, legal = observations(512, seed=4)
    actions = module(obs)
    assert legal[torch.arange(len(obs)), actions].all()
    assert torch.equal(actions, policy(obs))


class _Game:
    """Just enough of a Game for the scripted players."""

    def __init__(self) -> None:
        self.action_spaces = (spaces.Discrete(N_ACTIONS), spaces.Discrete(N_ACTIONS))
        self.layouts = (ObsLayout.from_sizes(board=FEATURES, action_mask=N_ACTIONS),) * 2
        self.id = "masked"


def test_scripted_players_choose_legal_moves_uniformly() -> None:
    obs, legal = observations(20000, seed=1)
    player = RandomPlayer(_Game(), 0, seed=0)
    actions = player.act(obs.numpy())
    assert legal.numpy()[np.arange(len(obs)), actions].all()
    # Uniform among the legal moves: rows with exactly the moves {0, 4} legal pick each ~half.
    rows = (legal.numpy() == [True, False, False, False, True]).all(axis=1)
    share = (actions[rows] == 0).mean()
    assert rows.sum() > 100 and abs(share - 0.5) < 0.12
    passive = PassivePlayer(_Game(), 1).act(obs.numpy())
    assert (passive == legal.numpy().argmax(axis=1)).all()
    # A row with no legal move (not this seat's turn) still gets an action in range.
    empty = np.zeros((3, FEATURES + N_ACTIONS), dtype=np.float32)
    assert ((player.act(empty) >= 0) & (player.act(empty) < N_ACTIONS)).all()


# -- GAE over the learner's own moves ------------------------------------------------------


def _rollout(steps: int, envs: int, seed: int):
    g = torch.Generator().manual_seed(seed)
    rewards = torch.randn(steps, envs, generator=g)
    values = torch.randn(steps, envs, generator=g)
    terminated = torch.rand(steps, envs, generator=g) < 0.1
    truncated = (torch.rand(steps, envs, generator=g) < 0.05) & ~terminated
    final_values = torch.where(truncated, torch.randn(steps, envs, generator=g), 0.0)
    last_values = torch.randn(envs, generator=g)
    return rewards, values, terminated, truncated, final_values, last_values


def test_turn_gae_with_every_ply_acting_is_gae() -> None:
    args = _rollout(40, 6, 0)
    acting = torch.ones(40, 6, dtype=torch.bool)
    want = compute_gae(*args, 0.97, 0.9)
    got = compute_turn_gae(*args, acting, 0.97, 0.9)
    assert torch.allclose(got[0], want[0], atol=1e-6)
    assert torch.allclose(got[1], want[1], atol=1e-6)


def _reference_turn_gae(args, acting, gamma, lam):
    """Per environment: compact the learner's moves into their own sequence and run plain GAE."""
    rewards, values, terminated, truncated, final_values, last_values = args
    steps, envs = rewards.shape
    adv = torch.zeros(steps, envs)
    for e in range(envs):
        moves = [t for t in range(steps) if acting[t, e]]
        r, v, term, trunc, fv = [], [], [], [], []
        for k, t in enumerate(moves):
            stop = moves[k + 1] if k + 1 < len(moves) else steps
            total, ended_term, ended_trunc, final = 0.0, False, False, 0.0
            for s in range(t, stop):
                total += float(rewards[s, e])
                if terminated[s, e] or truncated[s, e]:
                    ended_term, ended_trunc = bool(terminated[s, e]), bool(truncated[s, e])
                    final = float(final_values[s, e])
                    break
            r.append(total)
            v.append(float(values[t, e]))
            term.append(ended_term)
            trunc.append(ended_trunc and not ended_term)
            fv.append(final if ended_trunc and not ended_term else 0.0)
        if not moves:
            continue
        a, _ = compute_gae(
            torch.tensor(r).unsqueeze(1),
            torch.tensor(v).unsqueeze(1),
            torch.tensor(term).unsqueeze(1),
            torch.tensor(trunc).unsqueeze(1),
            torch.tensor(fv).unsqueeze(1),
            last_values[e : e + 1],
            gamma,
            lam,
        )
        adv[moves, e] = a[:, 0]
    return adv


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_turn_gae_equals_gae_over_each_learners_compacted_moves(seed: int) -> None:
    steps, envs = 60, 5
    args = _rollout(steps, envs, seed)
    g = torch.Generator().manual_seed(100 + seed)
    # Alternating turns that restart at every episode end, with a random first mover.
    acting = torch.zeros(steps, envs, dtype=torch.bool)
    turn = torch.rand(envs, generator=g) < 0.5
    for t in range(steps):
        acting[t] = turn
        ended = args[2][t] | args[3][t]
        turn = torch.where(ended, torch.rand(envs, generator=g) < 0.5, ~turn)
    got, returns = compute_turn_gae(*args, acting, 0.95, 0.8)
    want = _reference_turn_gae(args, acting, 0.95, 0.8)
    assert torch.allclose(got, want, atol=1e-5)
    values = args[1]
    assert torch.equal(returns[~acting], values[~acting])
    assert (got[~acting] == 0).all()


def test_turn_gae_credits_the_opponents_winning_ply_to_the_learners_last_move() -> None:
    # Ply 0: the learner moves; ply 1: the opponent wins (learner reward -1, terminated).
    rewards = torch.tensor([[0.0], [-1.0]])
    values = torch.tensor([[0.3], [9.0]])  # V at the opponent's ply is never used
    terminated = torch.tensor([[False], [True]])
    truncated = torch.zeros(2, 1, dtype=torch.bool)
    acting = torch.tensor([[True], [False]])
    adv, ret = compute_turn_gae(
        rewards,
        values,
        terminated,
        truncated,
        torch.zeros(2, 1),
        torch.zeros(1),
        acting,
        0.99,
        0.95,
    )
    assert adv[0, 0] == pytest.approx(-1.0 - 0.3)
    assert ret[0, 0] == pytest.approx(-1.0)


def test_masked_policy_checks_fit_against_the_games_mask() -> None:
    from robustrl.policies.io import check_fits

    game = _Game()
    game.observation_spaces = (spaces.Box(0, 1, (FEATURES + N_ACTIONS,)),) * 2
    arch = masked_policy().arch
    check_fits(arch.obs_dim, arch.action, game, 0, "p", arch.action_mask)  # fits
    with pytest.raises(PolicyLoadError, match="reads its legal moves"):
        check_fits(arch.obs_dim, arch.action, game, 0, "p", (0, N_ACTIONS))
    # An unmasked policy fits a masked game: the game's own rule handles its illegal moves.
    check_fits(arch.obs_dim, arch.action, game, 0, "p", None)
