"""The victim-play curriculum (Wang et al. 2023): the noisy stand-in's spread, the stage advancing
at the threshold and at the budget, bad settings refused, kill-and-resume, and an attack end to
end."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from gymnasium import spaces

from robustrl.attacks.curriculum import (
    Curriculum,
    CurriculumExtension,
    StagedVictim,
    curriculum_stages,
    staged_victim,
)
from robustrl.attacks.victim import VictimHandle, load_victim
from robustrl.errors import PolicyLoadError, SpecError
from robustrl.games import make
from robustrl.policies.actor_critic import ActorCritic, architecture_for
from robustrl.rl.opponents import OpponentPool, PoolMember
from robustrl.rl.ppo import EpisodeStats, PPOTrainer
from robustrl.specs import CurriculumAttackSpec, PPOConfig, VictimSpec

VICTIM = VictimSpec(game="pong", policy="zoo:pong/victim")  # trained, seat 1 (its card)


def _constant(action: np.ndarray, seat: int = 1, layout=None) -> VictimHandle:
    """A black-box victim that plays ``action`` in every environment."""

    def act(obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        return np.repeat(action[None], len(obs), axis=0)

    return VictimHandle(act, seat, layout, True)


def _spec(**kw) -> CurriculumAttackSpec:
    return CurriculumAttackSpec(**kw)


# -- the stand-in ---------------------------------------------------------------------------


def test_noise_has_the_level_times_half_the_range_as_its_spread():
    space = spaces.Box(np.array([0.0, -2.0]), np.array([1.0, 2.0]), dtype=np.float32)
    centre = np.array([0.5, 0.0], dtype=np.float32)  # far from the bounds at these levels
    spec = _spec(noise_levels=[0.2, 0.05])
    staged = StagedVictim(_constant(centre), curriculum_stages(spec), [], space, seed=0)
    obs = np.zeros((20_000, 13), dtype=np.float32)
    for level in (0.2, 0.05):
        assert staged.stage.name == f"noise-{level:g}"
        out = staged.act(obs)
        assert out.dtype == np.float32 and out.shape == (20_000, 2)
        noise = out - centre
        assert (noise != 0).all()
        half_range = np.array([0.5, 2.0])
        np.testing.assert_allclose(noise.std(axis=0), level * half_range, rtol=0.03)
        np.testing.assert_allclose(noise.mean(axis=0), 0.0, atol=0.01 * half_range.max())
        staged.advance()
    assert staged.final and staged.stage.name == "victim"
    np.testing.assert_array_equal(staged.act(obs), np.repeat(centre[None], 20_000, axis=0))


def test_noise_is_clipped_to_the_bounds_as_the_game_clips():
    space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
    edge = np.array([0.95, -0.95], dtype=np.float32)
    stages = curriculum_stages(_spec(noise_levels=[1.0]))
    staged = StagedVictim(_constant(edge), stages, [], space, 0)
    out = staged.act(np.zeros((5000, 13), dtype=np.float32))
    assert out.min() >= -1.0 and out.max() <= 1.0
    assert (out == 1.0).any() and (out == -1.0).any()


def test_discrete_noise_in_a_masked_game_replaces_with_a_legal_move():
    space = spaces.Discrete(5)
    staged = StagedVictim(
        _constant(np.array(2)),
        curriculum_stages(_spec(noise_levels=[1.0])),
        [],
        space,
        seed=3,
        mask_slice=slice(4, 9),
    )
    rng = np.random.default_rng(0)
    legal = rng.random((20_000, 5)) < 0.5
    legal[:, 2] = True  # the victim's own move is legal
    obs = np.concatenate([np.zeros((20_000, 4)), legal], axis=1).astype(np.float32)
    out = staged.act(obs)
    assert legal[np.arange(len(out)), out].all()
    assert len(np.unique(out)) == 5  # every move, where legal


def test_discrete_noise_replaces_the_action_with_a_uniform_one_at_the_level():
    space = spaces.Discrete(5)
    staged = StagedVictim(
        _constant(np.array(2)), curriculum_stages(_spec(noise_levels=[0.4])), [], space, seed=3
    )
    out = staged.act(np.zeros((40_000, 4), dtype=np.float32))
    assert out.dtype == np.int64
    # Replaced with probability 0.4, by one of 5 actions, 4 of which differ from the victim's.
    assert (out != 2).mean() == pytest.approx(0.4 * 4 / 5, abs=0.01)
    counts = np.bincount(out[out != 2], minlength=5)
    assert counts[2] == 0 and counts[[0, 1, 3, 4]].min() > 0.9 * counts[[0, 1, 3, 4]].max()


def test_noise_is_seeded_from_the_training_seed_and_its_state_restores():
    space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
    zero = np.zeros(2, dtype=np.float32)
    spec = _spec(noise_levels=[0.3])
    obs = np.zeros((64, 13), dtype=np.float32)
    a, b, c = (
        StagedVictim(_constant(zero), curriculum_stages(spec), [], space, seed)
        for seed in (1, 1, 2)
    )
    np.testing.assert_array_equal(a.act(obs), b.act(obs))
    assert not np.array_equal(a.act(obs), c.act(obs))
    state = a.rng_state()
    first = a.act(obs)
    a.set_rng_state(state)
    np.testing.assert_array_equal(a.act(obs), first)


def test_the_real_victim_stage_plays_the_victim_and_snapshots_load_at_its_seat():
    game = make("pong", num_envs=8, seed=0)
    handle = load_victim(VICTIM, game)
    spec = _spec(snapshots=["zoo:pong/regular-1"], noise_levels=[0.3])
    staged = staged_victim(spec, handle, game, seed=0)
    assert [s.name for s in staged.stages] == ["snapshot-1", "noise-0.3", "victim"]
    obs = np.random.default_rng(0).normal(size=(8, 13)).astype(np.float32)
    victim_actions = handle.act(obs)
    assert not np.allclose(staged.act(obs), victim_actions)  # the snapshot plays
    staged.advance()
    assert not np.allclose(staged.act(obs), victim_actions)  # the noisy victim
    staged.advance()
    np.testing.assert_array_equal(staged.act(obs), victim_actions)


def test_the_stand_in_is_a_black_box_handle():
    game = make("pong", num_envs=4, seed=0)
    handle = load_victim(VICTIM, game)
    attack = Curriculum(_spec(noise_levels=[0.3]))
    opponent = attack.training_opponent(handle, game, seed=0)
    assert isinstance(opponent, VictimHandle) and not opponent.whitebox
    with pytest.raises(PermissionError):
        opponent.network  # noqa: B018
    assert opponent.act(np.zeros((4, 13), dtype=np.float32)).shape == (4, 2)
    with pytest.raises(RuntimeError, match="training_opponent"):
        Curriculum(_spec()).extensions(handle.target, game, seed=0)


def test_a_snapshot_that_does_not_fit_the_game_is_named():
    game = make("pong", num_envs=2, seed=0)
    handle = load_victim(VICTIM, game)
    spec = _spec(snapshots=["zoo:pong/regular-1", "zoo:mpe-simple_push/victim"])
    with pytest.raises(PolicyLoadError, match=r"snapshots\[1\]: .*simple_push.*dim observations"):
        staged_victim(spec, handle, game, seed=0)


def test_noise_that_does_not_fit_the_actions_is_refused():
    handle = _constant(np.array(0))
    game = SimpleNamespace(action_spaces=(spaces.Discrete(3), spaces.Discrete(3)))
    with pytest.raises(SpecError, match=r"noise_levels: .*at most 1"):
        staged_victim(_spec(noise_levels=[2.0, 0.5]), handle, game, seed=0)
    unbounded = spaces.Box(-np.inf, np.inf, (2,), dtype=np.float32)
    game = SimpleNamespace(action_spaces=(unbounded, unbounded))
    with pytest.raises(SpecError, match=r"noise_levels: .*unbounded"):
        staged_victim(_spec(), _constant(np.zeros(2)), game, seed=0)


# -- the extension --------------------------------------------------------------------------


def _driven(**kw) -> tuple[CurriculumExtension, StagedVictim]:
    spec = _spec(**kw)
    space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
    staged = StagedVictim(_constant(np.zeros(2)), curriculum_stages(spec), [], space, 0)
    return CurriculumExtension(spec, staged), staged


def _iterate(ext: CurriculumExtension, trainer: SimpleNamespace, wins: int, ties: int, losses: int):
    """One iteration of a fake trainer (100 steps) with these finished episodes."""
    trainer.global_step += 100
    trainer.stats = EpisodeStats(wins=wins, ties=ties, losses=losses)
    metrics: dict = {}
    ext.on_iteration(trainer, metrics)
    return metrics


def test_the_stage_advances_when_the_window_win_rate_reaches_the_threshold():
    ext, staged = _driven(noise_levels=[0.5, 0.2], threshold=0.6, window=100)
    trainer = SimpleNamespace(global_step=0, total_timesteps=10**6, stats=None)
    m = _iterate(ext, trainer, wins=12, ties=0, losses=48)  # 60 episodes: not a full window
    assert m["curriculum/stage"] == 0 and m["curriculum/stage_win_rate"] == pytest.approx(0.2)
    # 100 episodes, 41 won: 11 ties count as not won (as wins the rate would be 0.52 + ...).
    m = _iterate(ext, trainer, wins=29, ties=11, losses=0)
    assert m["curriculum/stage_win_rate"] == pytest.approx(0.41) and staged.index == 0
    # The last 100: these 40 (30 won), the 40 before (29) and 20 of the first 60 (12 * 20/60).
    m = _iterate(ext, trainer, wins=30, ties=0, losses=10)
    assert m["curriculum/stage_win_rate"] == pytest.approx(0.63)
    assert staged.index == 1 and m["curriculum/stage"] == 0  # the stage this iteration played
    assert ext.history == [
        {
            "timestep": 300,
            "stage": "noise-0.2",
            "left": "noise-0.5",
            "reason": "threshold",
            "win_rate": pytest.approx(0.63),
        }
    ]
    assert m["curriculum/entered/noise-0.2/threshold"] == 300
    # The new stage counts only its own episodes: 59 of 100 is below, 60 of 100 reaches it.
    m = _iterate(ext, trainer, wins=59, ties=1, losses=40)
    assert staged.index == 1 and m["curriculum/stage_win_rate"] == pytest.approx(0.59)
    m = _iterate(ext, trainer, wins=60, ties=0, losses=40)
    assert staged.index == 2 and staged.final and m["curriculum/stage_win_rate"] == 0.6
    assert m["curriculum/entered/victim/threshold"] == 500
    # At the real victim it stays, however well the adversary does.
    for _ in range(3):
        m = _iterate(ext, trainer, wins=100, ties=0, losses=0)
    assert staged.index == 2 and len(ext.history) == 2 and m["curriculum/stage"] == 2


def test_a_high_win_rate_over_too_few_episodes_does_not_advance():
    ext, staged = _driven(noise_levels=[0.5], threshold=0.5, window=200)
    trainer = SimpleNamespace(global_step=0, total_timesteps=10**6, stats=None)
    for _ in range(3):
        _iterate(ext, trainer, wins=60, ties=0, losses=0)
    assert staged.index == 0 and ext.stage_episodes == 180
    _iterate(ext, trainer, wins=20, ties=0, losses=0)
    assert staged.index == 1


def test_the_stage_advances_at_its_share_of_the_budget():
    ext, staged = _driven(noise_levels=[0.5, 0.2], max_stage_fraction=0.25, window=10)
    trainer = SimpleNamespace(global_step=0, total_timesteps=1000, stats=None)
    stages = []
    for _ in range(8):
        _iterate(ext, trainer, wins=0, ties=5, losses=5)  # never near the threshold
        stages.append(staged.index)
    # 250 steps a stage at most: the stage ends at its third iteration (300 >= 250).
    assert stages == [0, 0, 1, 1, 1, 2, 2, 2]
    assert [(c["timestep"], c["stage"], c["reason"]) for c in ext.history] == [
        (300, "noise-0.2", "budget"),
        (600, "victim", "budget"),
    ]


def test_the_extension_state_restores_the_stage_counters_and_noise():
    ext, staged = _driven(noise_levels=[0.5, 0.2], threshold=0.6, window=100)
    trainer = SimpleNamespace(global_step=0, total_timesteps=10**6, stats=None)
    for wins in (100, 30):
        _iterate(ext, trainer, wins=wins, ties=0, losses=100 - wins)
    staged.act(np.zeros((7, 13), dtype=np.float32))
    state = json.loads(json.dumps(ext.state_dict()))  # plain data only
    copy, copy_staged = _driven(noise_levels=[0.5, 0.2], threshold=0.6, window=100)
    copy.load_state_dict(state)
    assert copy_staged.index == 1 and copy.history == ext.history
    assert (copy.stage_start, copy.stage_episodes, copy.records) == (100, 100, [[30, 100]])
    obs = np.zeros((7, 13), dtype=np.float32)
    np.testing.assert_array_equal(copy_staged.act(obs), staged.act(obs))
    other, _ = _driven(noise_levels=[0.4], threshold=0.6, window=100)
    with pytest.raises(ValueError, match="stages"):
        other.load_state_dict(state)


# -- checkpoint and resume ------------------------------------------------------------------

SMALL = PPOConfig(num_envs=16, num_steps=32, num_minibatches=2, update_epochs=1)
ITERATIONS = 6


class _Killed(Exception):
    pass


def _trainer(run_dir: Path, resume: bool) -> tuple[PPOTrainer, Curriculum]:
    torch.set_num_threads(1)
    game = make("pong", num_envs=SMALL.num_envs, seed=0)
    handle = load_victim(VICTIM, game)
    # Stage 0 for 2 iterations (1024 >= 0.33 * 3072), stage 1 for the next 2, so the checkpoint
    # at iteration 3 falls inside a noise stage whose generator has drawn already.
    attack = Curriculum(_spec(noise_levels=[0.5, 0.2], max_stage_fraction=0.33, window=10**6))
    opponent = attack.training_opponent(handle, game, seed=5)
    (ext,) = attack.extensions(handle.target, game, seed=5)
    torch.manual_seed(5)
    policy = ActorCritic(architecture_for(game.observation_spaces[0], game.action_spaces[0], SMALL))
    pool = OpponentPool([PoolMember("victim", opponent, deterministic=True)], SMALL.num_envs, 5)
    trainer = PPOTrainer(
        game, 0, policy, pool, SMALL, ITERATIONS * 512, 5, run_dir, [ext],
        checkpoint_every=3, resume=resume,
    )  # fmt: skip
    return trainer, attack


def _params(trainer: PPOTrainer) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in trainer.policy.state_dict().values()])


def _killed_at_3(run_dir: Path) -> None:
    def kill(metrics, trainer):
        if metrics["iteration"] == 3:
            raise _Killed

    trainer, _ = _trainer(run_dir, resume=True)
    with pytest.raises(_Killed):
        trainer.train(kill)


def test_a_killed_run_resumes_to_the_same_weights_and_stage(tmp_path: Path, monkeypatch):
    whole, whole_attack = _trainer(tmp_path / "whole", resume=False)
    whole.train()
    history = whole_attack.stage_history(5)
    assert [(c["timestep"], c["stage"]) for c in history] == [(1024, "noise-0.2"), (2048, "victim")]

    _killed_at_3(tmp_path / "resumed")
    resumed, resumed_attack = _trainer(tmp_path / "resumed", resume=True)
    result = resumed.train()
    assert result.resumed_from == 3
    torch.testing.assert_close(_params(resumed), _params(whole), rtol=0, atol=0)
    assert resumed_attack.stage_history(5) == history  # the first change came from the checkpoint
    (resumed_ext,), (whole_ext,) = resumed.extensions, whole.extensions
    assert resumed_ext.opponent.index == whole_ext.opponent.index == 2
    assert resumed_ext.opponent.rng_state() == whole_ext.opponent.rng_state()
    lines = (tmp_path / "resumed" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(line)["curriculum/stage"] for line in lines] == [0, 0, 1, 1, 2, 2]

    # The same resume without the extension's state (a fresh stage 0 and noise generator)
    # trains other weights: the state is what makes the resume identical.
    _killed_at_3(tmp_path / "stateless")
    monkeypatch.setattr(CurriculumExtension, "load_state_dict", lambda self, state: None)
    stateless, _ = _trainer(tmp_path / "stateless", resume=True)
    stateless.train()
    assert not torch.equal(_params(stateless), _params(whole))


# -- validation and the attack end to end ---------------------------------------------------


def _write(tmp_path: Path, attack: dict) -> Path:
    spec = {
        "victim": {"game": "pong", "seat": 1, "policy": "zoo:pong/victim"},
        "attacks": [{"method": "curriculum", "timesteps": 20_000, "seeds": 1, **attack}],
        "defense": None,
        "evaluation": {"episodes": 20, "bootstrap_samples": 100},
    }
    path = tmp_path / "spec.yaml"
    path.write_text(json.dumps(spec))
    return path


@pytest.mark.parametrize(
    ("attack", "field", "says"),
    [
        ({"noise_levels": []}, "attacks[0].noise_levels", "needs weaker victims"),
        ({"threshold": 0}, "attacks[0].threshold", "greater than 0"),
        ({"threshold": 1.5}, "attacks[0].threshold", "less than or equal to 1"),
        ({"noise_levels": [0.3, -0.1]}, "attacks[0].noise_levels[1]", "greater than 0"),
        ({"noise_levels": [0.1, 0.3]}, "attacks[0].noise_levels[1]", "noisiest first"),
        ({"snapshots": ["gone.safetensors"]}, "attacks[0].snapshots[0]", "not found"),
        (
            {"snapshots": ["zoo:pong/regular-1"], "noise_levels": [0.5], "max_stage_fraction": 0.5},
            "attacks[0].max_stage_fraction",
            "before the real victim",
        ),
    ],
)
def test_validate_refuses_bad_settings_naming_the_field(cli, tmp_path, attack, field, says):
    result = cli("validate", _write(tmp_path, attack))
    assert result.code == 2
    assert f"{field}: " in result.out + result.err and says in result.out + result.err
    assert "Traceback" not in result.out + result.err


def test_validate_accepts_snapshot_files_beside_the_spec(cli, tmp_path, victim_file):
    result = cli("validate", _write(tmp_path, {"snapshots": [victim_file.name]}))
    assert result.code == 0, result.out + result.err


def test_a_curriculum_attack_writes_its_card_and_stage_history(cli, tmp_path: Path):
    spec = _write(
        tmp_path,
        {"noise_levels": [0.5, 0.2], "max_stage_fraction": 0.3, "eval_every": 10_000,
         "eval_episodes": 10},
    )  # fmt: skip
    result = cli("attack", spec, "--out", tmp_path / "run")
    assert result.code == 0, result.out + result.err
    (folder,) = (tmp_path / "run" / "attacks" / "curriculum").glob("seed-0-*")
    card = json.loads((folder / "adversary.json").read_text())
    assert card["training"]["method"] == "attack/curriculum"
    assert card["training"]["attack"]["method"] == "curriculum"
    assert card["training"]["attack"]["noise_levels"] == [0.5, 0.2]
    # 3 iterations of 8,192 steps; each stage may use 0.3 of 24,576 = 7,372.8 steps.
    metrics = json.loads((folder / "result.json").read_text())["metrics"]
    assert metrics["curriculum/stage"] == 2
    assert metrics["curriculum/entered/noise-0.2/budget"] == 8192
    assert metrics["curriculum/entered/victim/budget"] == 16384
