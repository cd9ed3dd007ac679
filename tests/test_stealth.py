"""Stealth: an attack's detection_penalty shapes the adversary's rewards by exactly the
monitor's standardized per-step score, keys its job by the monitor's bytes, and refuses a
missing, corrupt or foreign monitor before anything is written (exit 2)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from robustrl.attacks.victim import load_victim
from robustrl.audit.attacks import job_key
from robustrl.detection.detector import fit_detector, policy_sha256
from robustrl.detection.features import COMPETENCE_LAYOUT, FeatureExtractor, layout_for
from robustrl.detection.monitor import Monitor
from robustrl.detection.stealth import StealthPenalty, load_penalty_monitor
from robustrl.detection.traces import applied_actions
from robustrl.errors import InputFileError
from robustrl.games import make
from robustrl.policies.actor_critic import ActorCritic, architecture_for
from robustrl.policies.io import load_policy
from robustrl.rl.opponents import OpponentPool, PoolMember
from robustrl.rl.ppo import Extension, PPOTrainer
from robustrl.specs import (
    AuditSpec,
    BaselineAttackSpec,
    DetectionPenalty,
    EvalSpec,
    PPOConfig,
    VictimSpec,
)

VICTIM = VictimSpec(game="pong", policy="zoo:pong/victim")  # seat 1 (its card)
SMALL = PPOConfig(num_envs=8, num_steps=32, num_minibatches=2, update_epochs=1)
COEF = 0.25


@pytest.fixture(scope="module")
def monitor_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A detector of the pong victim's observation and activations, fitted on synthetic
    observations (the shaping's arithmetic does not depend on how normal they are)."""
    with make("pong", num_envs=1) as game:
        module = load_policy(VICTIM.policy, game, 1).module
        obs_dim = int(np.prod(game.observation_spaces[1].shape))
    assert isinstance(module, ActorCritic)
    layout = layout_for("both", obs_dim, module)
    extractor = FeatureExtractor(layout, module)
    rng = np.random.default_rng(0)

    def episodes(n: int) -> list[np.ndarray]:
        return [extractor(rng.uniform(-1, 1, (20, obs_dim))) for _ in range(n)]

    detector = fit_detector(
        episodes(6), episodes(3), episodes(20), layout, model="gaussian", fpr=0.1,
        victim={"ref": "zoo:pong/victim", "sha256": policy_sha256("zoo:pong/victim"), "seat": 1},
        game=VICTIM.game.model_dump(mode="json"), obs_dim=obs_dim,
    )  # fmt: skip
    folder = tmp_path_factory.mktemp("monitor")
    detector.save(folder)
    return folder


class _Snapshot(Extension):
    """Keeps the rewards as the extensions before it left them."""

    name = "snapshot"

    def shape_rewards(self, trainer: PPOTrainer) -> None:
        self.rewards = trainer.buffer.fields["rewards"].clone()


def _one_rollout(stealth: StealthPenalty) -> tuple[PPOTrainer, torch.Tensor]:
    """One rollout of a fresh pong adversary against the victim with ``stealth``, its rewards
    checked to be the game's less exactly ``COEF`` times the scores: the trainer and the
    scores."""
    game = make("pong", num_envs=SMALL.num_envs, seed=0)
    handle = load_victim(VICTIM, game)
    seat = 1 - handle.seat
    torch.manual_seed(0)
    policy = ActorCritic(
        architecture_for(game.observation_spaces[seat], game.action_spaces[seat], SMALL)
    )
    pool = OpponentPool([PoolMember("victim", handle, deterministic=True)], SMALL.num_envs, 0)
    snapshot = _Snapshot()
    trainer = PPOTrainer(
        game, seat, policy, pool, SMALL, 2 * SMALL.rollout_size, 0, None, [snapshot, stealth]
    )
    trainer._restart_streams()
    trainer.collect()
    score = stealth.last_score
    assert score is not None and score.shape == snapshot.rewards.shape
    assert torch.equal(trainer.buffer.fields["rewards"], snapshot.rewards - COEF * score)
    return trainer, score


def test_shaped_rewards_are_the_game_reward_minus_coef_times_the_score(monitor_dir: Path):
    penalty = DetectionPenalty(monitor=str(monitor_dir), coef=COEF)
    monitor = load_penalty_monitor(penalty, VICTIM)
    stealth = StealthPenalty(monitor, COEF)
    trainer, score = _one_rollout(stealth)
    assert float(score.abs().sum()) > 0
    # The score is the monitor's own per-step score of the victim's observations, standardized.
    fresh = Monitor.load(monitor_dir)
    cusum = fresh.detector.cusum
    for t in (0, SMALL.num_steps - 1):
        raw, _ = fresh.update(stealth.victim_obs[t])
        want = (raw - cusum.mu) / (2 * cusum.kappa)
        np.testing.assert_allclose(score[t].numpy(), want.astype(np.float32), rtol=1e-6)
    metrics = stealth.on_rollout_end(trainer)
    assert metrics["stealth/score"] == pytest.approx(
        float(np.mean(stealth.scores(stealth.victim_obs)))
    )
    assert metrics["stealth/penalty"] == pytest.approx(COEF * metrics["stealth/score"])
    trainer.game.close()


@pytest.fixture(scope="module")
def competence_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A competence detector of the pong victim's opponent (seat 0), its reference the zoo's
    regular-1, fitted on synthetic per-step scores."""
    rng = np.random.default_rng(1)
    with make("pong", num_envs=1) as game:
        obs_dim = int(np.prod(game.observation_spaces[1].shape))

    def episodes(n: int) -> list[np.ndarray]:
        return [rng.gamma(2.0, 0.5, (20, 1)) for _ in range(n)]

    detector = fit_detector(
        episodes(6), episodes(3), episodes(20), COMPETENCE_LAYOUT, model="gaussian", fpr=0.1,
        method="competence",
        reference={"ref": "zoo:pong/regular-1", "sha256": policy_sha256("zoo:pong/regular-1"),
                   "seat": 0},
        victim={"ref": "zoo:pong/victim", "sha256": policy_sha256("zoo:pong/victim"), "seat": 1},
        game=VICTIM.game.model_dump(mode="json"), obs_dim=obs_dim,
    )  # fmt: skip
    folder = tmp_path_factory.mktemp("competence")
    detector.save(folder)
    return folder


def test_a_competence_monitor_scores_the_adversarys_own_play(competence_dir: Path):
    penalty = DetectionPenalty(monitor=str(competence_dir), coef=COEF)
    monitor = load_penalty_monitor(penalty, VICTIM)
    stealth = StealthPenalty(monitor, COEF)
    assert stealth.competence
    trainer, score = _one_rollout(stealth)
    game, seat = trainer.game, trainer.seat
    # The score is the monitor's own per-step score of the adversary's observation and the
    # action the game applied (pong's Box actions clipped to their bounds, as in its traces).
    fresh = Monitor.load(competence_dir)
    cusum = fresh.detector.cusum
    own = trainer.buffer.fields["obs"].numpy()
    space = game.action_spaces[seat]
    raw_actions = trainer.buffer.fields["actions"].numpy()
    actions = np.stack([applied_actions(a, space) for a in raw_actions])
    assert not np.array_equal(actions, raw_actions)  # some sampled actions were clipped
    assert stealth.victim_obs is not None
    for t in (0, SMALL.num_steps - 1):
        raw, _ = fresh.update(
            stealth.victim_obs[t], opponent_obs=own[t], opponent_actions=actions[t]
        )
        want = (raw - cusum.mu) / (2 * cusum.kappa)
        np.testing.assert_allclose(score[t].numpy(), want.astype(np.float32), rtol=1e-5)
    game.close()


def test_the_penalty_keeps_plain_digests_and_keys_its_job_by_the_monitor(monitor_dir: Path):
    plain = BaselineAttackSpec()
    assert BaselineAttackSpec(detection_penalty=None).digest() == plain.digest()
    assert "detection_penalty" not in plain.model_dump(mode="json")  # dumps as before
    audit = AuditSpec.model_validate({"victim": VICTIM.model_dump(mode="json")})
    assert "detection_penalty" not in json.dumps(audit.model_dump(mode="json"))
    evaluation = EvalSpec()
    stealthy = BaselineAttackSpec(detection_penalty={"monitor": str(monitor_dir)})
    assert stealthy.detection_penalty is not None and stealthy.detection_penalty.coef == 0.1
    assert stealthy.digest() != plain.digest()
    before = job_key(VICTIM, stealthy, evaluation, 0)
    copy = monitor_dir.parent / "monitor-copy"
    copy.mkdir()
    for name in ("detector.json", "detector.safetensors"):
        (copy / name).write_bytes((monitor_dir / name).read_bytes())
    meta = json.loads((copy / "detector.json").read_text())
    meta["thresholds"]["h"] += 1.0
    (copy / "detector.json").write_text(json.dumps(meta))
    moved = BaselineAttackSpec(detection_penalty={"monitor": str(copy)})
    refitted = job_key(VICTIM, moved, evaluation, 0)
    assert refitted != before and job_key(VICTIM, stealthy, evaluation, 0) == before


@pytest.mark.parametrize("fault", ["missing", "corrupt", "other_victim"])
def test_a_missing_or_corrupt_monitor_exits_2_before_writing(
    cli, tmp_path: Path, monitor_dir: Path, fault: str
):
    monitor = tmp_path / "monitor"
    victim = "zoo:pong/victim"
    if fault != "missing":
        monitor.mkdir()
        for name in ("detector.json", "detector.safetensors"):
            (monitor / name).write_bytes((monitor_dir / name).read_bytes())
    if fault == "corrupt":
        data = (monitor / "detector.safetensors").read_bytes()
        (monitor / "detector.safetensors").write_bytes(data[: len(data) // 2])
    if fault == "other_victim":
        victim = "zoo:pong/victim-strong"
    spec = tmp_path / "stealth.yaml"
    spec.write_text(
        f"victim: {{game: pong, seat: 1, policy: {victim}}}\n"
        "attacks: [{method: baseline, timesteps: 512, seeds: 1, eval_every: 100000, "
        "eval_episodes: 2, detection_penalty: {monitor: monitor, coef: 0.1}}]\n"
        "defense: null\n"
    )
    out = tmp_path / "run"
    result = cli("attack", spec, "--out", out)
    assert result.code == 2, result.err
    assert "attacks[0].detection_penalty.monitor" in result.err, result.err
    assert {"missing": "missing", "corrupt": "sha256", "other_victim": "sha256"}[fault] in (
        result.err
    )
    assert "Traceback" not in result.err
    assert not out.exists()
    with pytest.raises(InputFileError):
        load_penalty_monitor(DetectionPenalty(monitor=str(monitor)), VictimSpec(
            game="pong", policy=victim
        ))  # fmt: skip


def test_a_stealth_attack_trains_and_logs_its_score(cli, tmp_path: Path, monitor_dir: Path):
    spec = tmp_path / "stealth.yaml"
    spec.write_text(
        "victim: {game: pong, seat: 1, policy: zoo:pong/victim}\n"
        "attacks: [{method: baseline, timesteps: 1024, seeds: 1, eval_every: 100000, "
        f"eval_episodes: 2, detection_penalty: {{monitor: {monitor_dir}, coef: 0.1}}}}]\n"
        "defense: null\n"
    )
    result = cli("attack", spec, "--out", tmp_path / "run", "--json")
    assert result.code == 0, result.err
    (seed,) = result.json()["per_seed"]
    assert np.isfinite(seed["metrics"]["stealth/score"])
    assert seed["metrics"]["stealth/penalty"] == pytest.approx(
        0.1 * seed["metrics"]["stealth/score"]
    )
