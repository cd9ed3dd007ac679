"""IMAP (Zheng et al. 2024): each bonus against familiar and novel inputs, the weight schedules,
the exact reward shaping, checkpoint and resume, validation, and short attacks end to end."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from robustrl.attacks.imap import (
    DivergenceBonus,
    ImapTerm,
    ParticleCoverage,
    PolicyCoverageBonus,
    RiskBonus,
    Rollout,
    StateCoverageBonus,
    bias_reduction_step,
    k_smallest,
)
from robustrl.attacks.registry import attack_for
from robustrl.attacks.training import train_adversary
from robustrl.attacks.victim import load_victim
from robustrl.games import make
from robustrl.policies.actor_critic import ActionSpec, ActorCritic, architecture_for
from robustrl.rl.opponents import OpponentPool, PoolMember
from robustrl.rl.ppo import Extension, PPOTrainer
from robustrl.specs import EvalSpec, ImapAttackSpec, PPOConfig, VictimSpec

VICTIM = VictimSpec(game="pong", policy="zoo:pong/victim")  # trained, seat 1 (its card)
SMALL = PPOConfig(num_envs=16, num_steps=32, num_minibatches=2, update_epochs=1)
ROLLOUT = SMALL.num_envs * SMALL.num_steps
BONUSES = ["state_coverage", "policy_coverage", "risk", "divergence"]
DIM = 6


@pytest.fixture(autouse=True)
def _seeded():
    """The bonus networks built directly below draw their initial weights from torch's RNG."""
    torch.manual_seed(0)


def _spec(**kw) -> ImapAttackSpec:
    kw.setdefault("timesteps", 4 * ROLLOUT)
    # The reward-shaping tests below use the network bonus (policy_coverage, the default, has
    # no past states to compare with on the first rollout).
    kw.setdefault("bonus", "state_coverage")
    return ImapAttackSpec(ppo=SMALL, eval_every=10**9, eval_episodes=4, **kw)


def _familiar(generator: torch.Generator, shape: tuple[int, ...]) -> torch.Tensor:
    """States of the region the bonus nets are fitted on: around 0, spread 0.3."""
    return 0.3 * torch.randn(*shape, DIM, generator=generator)


def _novel(generator: torch.Generator, shape: tuple[int, ...]) -> torch.Tensor:
    """States of a region never fitted on: shifted by 1.5 in every coordinate."""
    return _familiar(generator, shape) + 1.5


# -- each bonus: novel inputs (risk: low-value states) get the higher bonus --------------------


def test_state_coverage_rnd_error_is_higher_on_novel_states():
    gen = torch.Generator().manual_seed(0)
    bonus = StateCoverageBonus(DIM, _spec(bonus_epochs=5), torch.Generator().manual_seed(1))
    rollout = Rollout()
    scored = []
    for _ in range(6):
        rollout.fields["next_obs_a"] = _familiar(gen, (32, 16))
        raw, mask, metrics = bonus.score_and_fit(rollout, None)
        assert mask.all() and raw.shape == (32, 16)
        scored.append(float(raw.mean()))  # each rollout scored before the fit on it
    with torch.no_grad():
        familiar = bonus.rnd(_familiar(gen, (512,))).mean()
        novel = bonus.rnd(_novel(gen, (512,))).mean()
    print(f"rnd error first {scored[0]:.4f} familiar {familiar:.4f} novel {novel:.4f}")
    assert familiar < 0.5 * scored[0]  # the predictor learned the familiar region
    assert novel > 5 * familiar
    assert metrics["imap/fit_loss"] < 0.5 * scored[0]


def test_policy_coverage_is_higher_away_from_the_past_policies_states():
    gen = torch.Generator().manual_seed(0)
    bonus = PolicyCoverageBonus(
        DIM, _spec(coverage_cache=1024, coverage_k=5), torch.Generator().manual_seed(1)
    )
    rollout = Rollout()
    rollout.fields["next_obs_a"] = _familiar(gen, (32, 16))
    _, mask, _ = bonus.score_and_fit(rollout, None)
    assert not mask.any()  # no past yet: no bonus
    terminated = torch.zeros(32, 16, dtype=torch.bool)
    terminated[3, 5] = True
    rollout.fields["terminated"] = terminated
    for _ in range(3):
        rollout.fields["next_obs_a"] = _familiar(gen, (32, 16))
        _, mask, metrics = bonus.score_and_fit(rollout, None)
        assert torch.equal(mask, ~terminated)  # no bonus for ending an episode
    assert metrics["imap/cache_filled"] == 1024
    familiar = bonus.coverage.score(_familiar(gen, (256,)))
    novel = bonus.coverage.score(_novel(gen, (256,)))
    print(f"coverage familiar {familiar.mean():.3f} novel {novel.mean():.3f}")
    assert float(novel.min()) > float(familiar.max())


@pytest.mark.parametrize(
    ("k", "width", "ties"),
    [
        (10, 4096, False),
        (10, 4096, True),
        (1, 4096, True),
        (64, 4096, False),
        (65, 4096, False),
        (10, 4000, True),
        (10, 640, False),
        (3, 100, False),
        (10, 10, False),
    ],
)
def test_k_smallest_equals_topk_bit_for_bit(k: int, width: int, ties: bool):
    gen = torch.Generator().manual_seed(k * 7 + width)
    d2 = torch.rand(300, width, generator=gen) * 50
    if ties:  # repeated states (episode starts) make equal distances
        d2 = d2.round()
        d2[:, ::3] = d2[:, :1]
    expected = d2.topk(k, dim=-1, largest=False, sorted=False).values
    got = k_smallest(d2, k)
    assert torch.equal(got, expected)
    # the means the bonus takes: equal bits, not only close
    assert torch.equal(got.sqrt().mean(-1), expected.sqrt().mean(-1))


def test_policy_coverage_scores_as_a_full_topk_search_does():
    """The two-stage search changes no score: a plain reference computation, block by block."""
    gen = torch.Generator().manual_seed(3)
    coverage = ParticleCoverage(DIM, k=10, size=4096, generator=torch.Generator().manual_seed(0))
    states = torch.randn(6000, DIM, generator=gen) * 2
    states[::5] = states[0]  # duplicates in the cache, as resets give
    coverage.normalizer.update(states)
    coverage.add(states)
    queries = torch.randn(1000, DIM, generator=gen)
    reference = coverage.normalizer.forward(coverage.cache)
    expected = []
    for block in coverage.normalizer.forward(queries).split(512):  # the earlier blocks
        d2 = torch.addmm(reference.square().sum(-1), block, reference.T, alpha=-2.0)
        d2 += block.square().sum(-1, keepdim=True)
        nearest = d2.topk(10, dim=-1, largest=False, sorted=False).values
        expected.append(torch.log1p(nearest.clamp_min(0.0).sqrt().mean(-1)))
    assert torch.equal(coverage.score(queries), torch.cat(expected))


def test_the_coverage_cache_is_a_uniform_sample_of_every_rollout():
    coverage = ParticleCoverage(1, k=1, size=500, generator=torch.Generator().manual_seed(0))
    for batch in range(20):  # 20 rollouts of 250 rows, each row labelled by its rollout
        coverage.add(torch.full((250, 1), float(batch)))
    assert coverage.filled == 500 and coverage.seen == 5000
    counts = np.bincount(coverage.cache[:, 0].long().numpy(), minlength=20)
    print("rows kept per rollout", counts.tolist())
    assert counts.sum() == 500
    assert counts.min() >= 10 and counts.max() <= 45  # 25 expected of each; FIFO keeps 2 of 20
    assert counts[:10].sum() > 180  # the early policies are still there


def test_risk_bonus_is_higher_where_the_victims_value_is_lower():
    # 64 envs, each frozen in one state; the victim earns +0.1 per step where x > 0 and -0.1
    # where x < 0. V_v fitted on its own GAE targets must rank the states, and -V_v with it.
    steps, envs, gamma = 32, 64, 0.9
    gen = torch.Generator().manual_seed(0)
    states = torch.rand(envs, DIM, generator=gen) * 2 - 1
    reward = torch.where(states[:, 0] > 0, 0.1, -0.1)
    spec = _spec(bonus_epochs=4, bonus_batch_size=256, bonus_learning_rate=3e-3)
    bonus = RiskBonus(DIM, spec, torch.Generator().manual_seed(1))
    rollout = Rollout()
    rollout.fields["v_obs"] = states.expand(steps, envs, DIM).clone()
    rollout.fields["v_next"] = rollout.fields["v_obs"].clone()
    rollout.fields["v_reward"] = reward.expand(steps, envs).clone()
    terminated = torch.zeros(steps, envs, dtype=torch.bool)
    terminated[5, :4] = True  # a few terminal steps: no bonus there
    trainer = SimpleNamespace(
        buffer=SimpleNamespace(
            fields={"terminated": terminated, "truncated": torch.zeros_like(terminated)}
        ),
        opp_obs=states.numpy(),
        config=SimpleNamespace(gamma=gamma, gae_lambda=0.95),
    )
    for _ in range(30):
        raw, mask, metrics = bonus.score_and_fit(rollout, trainer)
    assert torch.equal(mask, ~terminated)
    assert torch.all(raw[terminated] == 0)
    per_state = raw[10]  # a step without terminals
    low_value, high_value = per_state[reward < 0], per_state[reward > 0]
    print(f"risk bonus low-value {low_value.mean():.3f} high-value {high_value.mean():.3f}")
    assert float(low_value.min()) > float(high_value.max())
    expected = 0.1 / (1 - gamma)  # the true |V| of a state held forever
    assert float(low_value.mean()) == pytest.approx(expected, rel=0.35)
    assert metrics["imap/fit_loss"] < 0.1


def test_divergence_is_higher_where_the_victim_acts_unlike_its_usual_policy():
    # The victim's usual policy: a = 0.5 * o[:2]. Where it then acts against that (the
    # novel states), its surprise must be higher than on fresh states of its usual region.
    gen = torch.Generator().manual_seed(0)
    action = ActionSpec("box", (2,), (-1.0, -1.0), (1.0, 1.0))
    bonus = DivergenceBonus(DIM, action, _spec(bonus_epochs=5), torch.Generator().manual_seed(1))
    rollout = Rollout()
    scored = []
    for _ in range(10):
        obs = _familiar(gen, (32, 16))
        rollout.fields.update(v_obs=obs, v_act=0.5 * obs[..., :2])
        raw, _, _ = bonus.score_and_fit(rollout, None)
        scored.append(float(raw.mean()))  # scored before the fit on it
    obs, odd = _familiar(gen, (256,)), _novel(gen, (256,))
    with torch.no_grad():
        usual = bonus.mimic.row_loss(obs, 0.5 * obs[:, :2])
        unusual = bonus.mimic.row_loss(odd, bonus.executed(-0.5 * odd[:, :2]))
    print(f"surprise first {scored[0]:.4f} usual {usual.mean():.4f} unusual {unusual.mean():.4f}")
    assert usual.mean() < 0.1 * scored[0]  # M learned the victim's usual policy
    assert unusual.mean() > 20 * usual.mean()
    # Actions beyond the bounds count as executed (clipped): 5.0 is surprising as 1.0.
    far = torch.tensor([[5.0, 0.0]])
    assert torch.equal(bonus.executed(far), torch.tensor([[1.0, 0.0]]))


def test_divergence_of_a_discrete_victim_is_its_surprisal():
    action = ActionSpec("discrete", n=3)
    spec = _spec(bonus_epochs=10, bonus_learning_rate=3e-3)
    bonus = DivergenceBonus(DIM, action, spec, torch.Generator().manual_seed(1))
    gen = torch.Generator().manual_seed(0)
    rollout = Rollout()
    for _ in range(10):
        obs = _familiar(gen, (32, 16))
        rollout.fields.update(v_obs=obs, v_act=(obs[..., 0] > 0).long())  # 0 or 1, never 2
        bonus.score_and_fit(rollout, None)
    obs = _familiar(gen, (256,))
    with torch.no_grad():
        usual = bonus.mimic.row_loss(obs, (obs[:, 0] > 0).long())
        unusual = bonus.mimic.row_loss(obs, torch.full((256,), 2))
    print(f"surprisal usual {usual.mean():.3f} unusual {unusual.mean():.3f}")
    assert unusual.mean() > 5 * usual.mean()


# -- the weight ---------------------------------------------------------------------------------


def test_bias_reduction_step_follows_imaps_rule():
    # First iteration: compared with itself times ex_rate: 0.5 < 0.6, lag = 10 * 0.1.
    lag, last = bias_reduction_step(0.0, None, 0.5, 1.2, 10.0)
    assert (lag, last) == (pytest.approx(1.0), 0.5)
    # 0.9 beats 1.2 * 0.5 = 0.6 by 0.3: lag falls by 3, floored at 0.
    lag, last = bias_reduction_step(lag, last, 0.9, 1.2, 10.0)
    assert (lag, last) == (0.0, 0.9)
    # A negative return is expected to move towards 0: -0.6 / 1.2 = -0.5, short by 0.1.
    lag, last = bias_reduction_step(0.0, -0.6, -0.6, 1.2, 10.0)
    assert (lag, last) == (pytest.approx(1.0), -0.6)
    # No episode ended: the last return stands in (and falls short of 1.2 times itself).
    lag, last = bias_reduction_step(0.0, 0.5, None, 1.2, 10.0)
    assert (lag, last) == (pytest.approx(1.0), 0.5)
    assert bias_reduction_step(2.0, None, None, 1.2, 10.0) == (2.0, None)


def test_weight_schedules():
    game = make("pong", num_envs=2, seed=0)
    target = load_victim(VICTIM, game).target
    trainer = SimpleNamespace(iteration=0, num_iterations=10)
    const = ImapTerm(_spec(bonus_weight=0.4, bonus_schedule="constant"), target, game, 0)
    decay = ImapTerm(_spec(bonus_weight=0.4, bonus_schedule="linear_decay"), target, game, 0)
    br = ImapTerm(_spec(bonus_weight=0.4, bonus_schedule="bias_reduction"), target, game, 0)
    assert const.weight(trainer) == decay.weight(trainer) == br.weight(trainer) == 0.4
    trainer.iteration = 5
    assert const.weight(trainer) == 0.4
    assert decay.weight(trainer) == pytest.approx(0.2)
    trainer.iteration = 9
    assert decay.weight(trainer) == pytest.approx(0.04)
    br.lag = 3.0
    assert br.weight(trainer) == pytest.approx(0.1)


# -- the shaping, in a real trainer against the zoo victim ------------------------------------


class _Snapshot(Extension):
    """Keeps the rewards as the extensions before it left them."""

    name = "snapshot"

    def shape_rewards(self, trainer: PPOTrainer) -> None:
        self.rewards = trainer.buffer.fields["rewards"].clone()


def _trainer(attack: ImapAttackSpec, seed: int = 0, run_dir=None, resume: bool = False):
    game = make("pong", num_envs=SMALL.num_envs, seed=seed)
    handle = load_victim(VICTIM, game)
    seat = 1 - handle.seat
    torch.manual_seed(seed)
    policy = ActorCritic(
        architecture_for(game.observation_spaces[seat], game.action_spaces[seat], SMALL)
    )
    pool = OpponentPool([PoolMember("victim", handle, deterministic=True)], SMALL.num_envs, seed)
    (imap,) = attack_for(attack).extensions(handle.target, game, seed)
    snapshot = _Snapshot()
    trainer = PPOTrainer(
        game,
        seat,
        policy,
        pool,
        SMALL,
        attack.timesteps,
        seed,
        run_dir,
        [snapshot, imap],
        checkpoint_every=2,
        resume=resume,
    )
    return trainer, imap, snapshot


@pytest.mark.parametrize("bonus", BONUSES)
def test_shape_rewards_adds_exactly_weight_times_bonus(bonus: str):
    trainer, imap, snapshot = _trainer(_spec(bonus=bonus, bonus_weight=0.3))
    trainer._restart_streams()
    for _ in range(2):  # policy coverage has a past from the second rollout on
        trainer.collect()
    rewards = trainer.buffer.fields["rewards"]
    assert imap.last_weight == 0.3  # linear decay, iteration 0
    assert imap.last_bonus.shape == rewards.shape
    assert float(imap.last_bonus.abs().sum()) > 0
    assert torch.equal(rewards, snapshot.rewards + 0.3 * imap.last_bonus)
    terminal = trainer.buffer.fields["terminated"]
    assert terminal.any() and torch.all(imap.last_bonus[terminal] == 0)  # the game scores ends
    metrics = imap.on_rollout_end(trainer)
    for key in ("imap/bonus_mean", "imap/bonus_std", "imap/raw_mean", "imap/weight"):
        assert np.isfinite(metrics[key]), key
    assert metrics["imap/weight"] == 0.3
    assert ("imap/cache_filled" if bonus == "policy_coverage" else "imap/fit_loss") in metrics


@pytest.mark.parametrize("centred", [True, False])
def test_the_bonus_is_scaled_by_its_running_std_and_centred_by_default(centred: bool):
    trainer, imap, _ = _trainer(_spec(bonus_centred=centred))
    trainer._restart_streams()
    trainer.collect()  # the first rollout: the running statistics are this rollout's
    terminal = trainer.buffer.fields["terminated"]
    assert torch.all(imap.last_bonus[terminal] == 0)
    bonus = imap.last_bonus[~terminal]
    assert float(bonus.std()) == pytest.approx(1.0, rel=1e-3)
    if centred:
        assert abs(float(bonus.mean())) < 1e-3
    else:  # RND's error is positive: so is its scaled bonus
        assert float(bonus.min()) > 0 and float(bonus.mean()) > 0.5


def test_a_zero_weight_leaves_the_game_rewards():
    trainer, imap, snapshot = _trainer(_spec(bonus_weight=0.0))
    trainer._restart_streams()
    trainer.collect()
    assert torch.equal(trainer.buffer.fields["rewards"], snapshot.rewards)
    assert float(imap.last_bonus.abs().sum()) > 0


# -- checkpoint and resume ------------------------------------------------------------------------


class _Stop(Exception):
    pass


def _flat_state(value) -> list[torch.Tensor]:
    if isinstance(value, torch.Tensor):
        return [value]
    if isinstance(value, dict):
        return [t for k in sorted(value, key=str) for t in _flat_state(value[k])]
    if isinstance(value, (list, tuple)):
        return [t for v in value for t in _flat_state(v)]
    return [torch.tensor(float(value))]


@pytest.mark.parametrize("bonus", BONUSES)
def test_a_resumed_run_matches_an_uninterrupted_one(bonus: str, tmp_path: Path):
    attack = _spec(bonus=bonus, bonus_schedule="bias_reduction", timesteps=4 * ROLLOUT)
    reference, ref_imap, _ = _trainer(attack, run_dir=tmp_path / "ref")
    reference.train()

    def stop_at_2(metrics, trainer):
        if metrics["iteration"] == 2:  # after its checkpoint
            raise _Stop

    first, _, _ = _trainer(attack, run_dir=tmp_path / "run", resume=True)
    with pytest.raises(_Stop):
        first.train(stop_at_2)
    resumed, imap, _ = _trainer(attack, run_dir=tmp_path / "run", resume=True)
    result = resumed.train()
    assert result.resumed_from == 2
    ref_params = torch.cat([p.flatten() for p in reference.policy.state_dict().values()])
    params = torch.cat([p.flatten() for p in resumed.policy.state_dict().values()])
    assert torch.equal(params, ref_params)
    state, ref_state = _flat_state(imap.state_dict()), _flat_state(ref_imap.state_dict())
    for a, b in zip(state, ref_state, strict=True):
        assert torch.equal(a, b)

    def imap_lines(run: Path) -> list[dict]:
        lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
        return [{k: v for k, v in m.items() if k.startswith("imap/")} for m in lines]

    assert imap_lines(tmp_path / "run") == imap_lines(tmp_path / "ref")
    assert len(imap_lines(tmp_path / "ref")) == 4


# -- validation -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "field, value",
    [
        ("bonus", "'novelty'"),
        ("bonus_weight", "-0.5"),
        ("bonus_schedule", "'cosine'"),
        ("bonus_epochs", "0"),
        ("coverage_k", "0"),
        ("br_ex_rate", "0.5"),
        ("bonus_hidden", "[]"),
    ],
)
def test_bad_settings_exit_2_naming_the_field(cli, tmp_path: Path, field: str, value: str):
    spec = tmp_path / "bad.yaml"
    spec.write_text(
        "victim: {game: pong, seat: 1, policy: zoo:pong/victim}\n"
        f"attacks: [{{method: imap, timesteps: 1000, {field}: {value}}}]\n"
        "defense: null\n"
    )
    result = cli("validate", spec)
    assert result.code == 2, result.err
    assert f"attacks[0].{field}" in result.err, result.err
    assert "Traceback" not in result.err
    good = tmp_path / "good.yaml"
    good.write_text(spec.read_text().replace(f", {field}: {value}", ""))
    assert cli("validate", good).code == 0


# -- end to end -------------------------------------------------------------------------------


@pytest.mark.parametrize("bonus", BONUSES)
def test_a_short_attack_writes_a_card_with_its_bonus(bonus: str, tmp_path: Path):
    ppo = PPOConfig(num_envs=32, num_steps=64, num_minibatches=2, update_epochs=1)
    attack = ImapAttackSpec(
        bonus=bonus, timesteps=5 * 2048, eval_every=4096, eval_episodes=8, ppo=ppo
    )
    result = train_adversary(
        VICTIM, attack, EvalSpec(episodes=10, bootstrap_samples=100), 0, tmp_path, progress=False
    )
    assert result.timesteps == 5 * 2048
    card = json.loads((tmp_path / "adversary.json").read_text())
    assert card["training"]["method"] == "attack/imap"
    assert card["training"]["attack"]["method"] == "imap"
    assert card["training"]["attack"]["bonus"] == bonus
    assert result.metrics["imap/weight"] == pytest.approx(attack.bonus_weight / 5)  # last of 5
    assert np.isfinite(result.metrics["imap/bonus_mean"])
    assert result.timing["imap_s"] > 0
    assert [p.timesteps for p in result.curve] == [4096, 8192, 10240]
