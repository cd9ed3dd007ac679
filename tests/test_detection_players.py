"""Verdicts on a player over several games: the thresholds, the blocks, the watch, the
detector file's ``games`` section and the monitor's episode scores (synthetic data)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from robustrl.detection import Monitor, PlayerWatch
from robustrl.detection.detector import fit_detector, load_detector
from robustrl.detection.features import FeatureLayout
from robustrl.detection.files import with_digests
from robustrl.detection.players import GAMES, block_verdicts, game_thresholds
from robustrl.errors import InputFileError

LAYOUT = FeatureLayout("observation", (("observation", 2),))


def test_thresholds_hold_the_false_alarm_rate_on_fresh_games_of_the_same_players():
    rng = np.random.default_rng(0)
    levels = [0.0, 0.5]  # two normal players, each with its own level
    calibration = [level + rng.normal(size=25) for level in levels]
    thresholds = game_thresholds(calibration, fpr=0.05, seed=1)
    assert sorted(thresholds) == list(GAMES)
    assert thresholds == game_thresholds(calibration, fpr=0.05, seed=1)  # seeded
    # Longer verdicts average the noise away: the threshold falls towards the higher level.
    assert thresholds[16] < thresholds[4] < thresholds[1]
    assert thresholds[16] > max(levels)
    for k in (1, 4, 16):
        fresh = np.concatenate([level + rng.normal(size=(4_000, k)) for level in levels])
        rate = float((fresh.mean(axis=1) > thresholds[k]).mean())
        assert rate < 0.1, (k, rate)
        # an adversary one standard deviation above the higher player is found more often
        shifted = (1.5 + rng.normal(size=(4_000, k))).mean(axis=1)
        assert (shifted > thresholds[k]).mean() > (0.6 if k == 16 else 0.2)


def test_thresholds_refuse_no_players_and_unbounded_games():
    with pytest.raises(ValueError, match="at least one"):
        game_thresholds([], 0.05)
    with pytest.raises(ValueError, match="between 1 and 1024"):
        game_thresholds([np.zeros(3)], 0.05, games=(2_000,))


def test_blocks_are_disjoint_and_drop_the_incomplete_one():
    scores = np.array([0.0, 2.0, 3.0, 3.0, 0.0, 0.0, 9.0])
    np.testing.assert_array_equal(block_verdicts(scores, 2, 1.5), [False, True, False])
    np.testing.assert_array_equal(block_verdicts(scores, 1, 2.5), scores > 2.5)
    assert block_verdicts(scores, 8, 0.0).size == 0


def test_watch_reads_the_last_games_only():
    watch = PlayerWatch(games=3, threshold=1.0)
    assert [watch.add(x) for x in (5.0, 5.0)] == [False, False]  # not enough games yet
    assert watch.add(-1.0)  # mean 3.0
    assert not watch.add(-2.0)  # 5, -1, -2: mean 0.67
    watch.reset()
    assert not watch.add(9.0)
    with pytest.raises(ValueError, match="between 1"):
        PlayerWatch(games=0, threshold=0.0)


def _fitted(tmp_path: Path):
    rng = np.random.default_rng(2)

    def episodes(n: int, shift: float = 0.0) -> list[np.ndarray]:
        return [rng.normal(size=(20, 2)) + shift for _ in range(n)]

    calibration = episodes(20) + episodes(20, shift=0.3)
    detector = fit_detector(
        episodes(20), episodes(10), calibration, LAYOUT, model="gaussian", fpr=0.05,
        calibration_players=[0] * 20 + [1] * 20, obs_dim=2,
        victim={"ref": "zoo:pong/victim", "sha256": None, "seat": 1}, game={"id": "pong"},
    )  # fmt: skip
    detector.save(tmp_path)
    return detector


def test_detector_records_its_game_thresholds_and_refuses_edits(tmp_path: Path):
    detector = _fitted(tmp_path)
    assert sorted(detector.game_thresholds) == list(GAMES)
    loaded = load_detector(tmp_path)
    assert loaded.game_thresholds == detector.game_thresholds
    assert PlayerWatch.of(loaded, 8).threshold == detector.game_thresholds[8]
    with pytest.raises(ValueError, match="not after 3"):
        PlayerWatch.of(loaded, 3)

    path = tmp_path / "detector.json"
    meta = json.loads(path.read_text())
    edited = {**meta, "games": {**meta["games"], "thresholds": {"8": 1e20}}}
    path.write_text(json.dumps(edited))
    with pytest.raises(InputFileError, match=re.escape("games: does not match the digest")):
        load_detector(tmp_path)
    forged = {**meta, "games": {**meta["games"], "thresholds": {"5000": 1.0}}}
    path.write_text(json.dumps(with_digests({**forged, "sections_sha256": None})))
    with pytest.raises(InputFileError, match="5000 games is more than 1024"):
        load_detector(tmp_path)
    # A file written before the verdicts (no games section) loads, with no thresholds.
    older = {k: v for k, v in meta.items() if k != "games"}
    path.write_text(json.dumps(with_digests({**older, "sections_sha256": None})))
    assert load_detector(tmp_path).game_thresholds == {}
    with pytest.raises(ValueError, match="none \\(an older file\\)"):
        PlayerWatch.of(load_detector(tmp_path), 8)


def test_monitor_episode_scores_are_the_episode_means_since_reset(tmp_path: Path):
    detector = _fitted(tmp_path)
    monitor = Monitor.load(tmp_path)
    rng = np.random.default_rng(5)
    obs = rng.normal(size=(12, 3, 2))
    for t in range(12):
        monitor.update(obs[t])
        if t == 4:
            monitor.reset(np.array([False, True, False]))
    expected = [detector.step_scores(obs[:, 0]).mean(), detector.step_scores(obs[5:, 1]).mean()]
    np.testing.assert_allclose(monitor.episode_scores()[:2], expected, rtol=1e-12)
    monitor.reset()
    assert np.isnan(monitor.episode_scores()).all()


def _row(role: str, label: str | None, rate: float, blocks: int):
    from robustrl.results import GamesVerdict, OpponentDetection

    flagged = round(rate * blocks)
    verdict = GamesVerdict(games=8, blocks=blocks, flagged=flagged, rate=rate, rate_ci=(0.0, 1.0))
    return OpponentDetection(
        opponent=label or "zoo:pong/regular-3", role=role, label=label, episodes=8 * blocks,
        mean_steps=100.0, mean_score=0.0, auroc=0.9, auroc_ci=(0.8, 1.0), alarm_rate=0.3,
        alarm_rate_ci=(0.2, 0.4), flagged=3, ttd_median=None, ttd_q1=None, ttd_q3=None,
        games=[verdict],
    )  # fmt: skip


def test_the_audit_verdict_judges_the_worst_adversary_as_a_player_too():
    from robustrl.audit.detection import detection_verdict
    from robustrl.results import AttackResult

    repo = Path(__file__).resolve().parent.parent
    attacks = json.loads((repo / "tests/fixtures/results-tiny.json").read_text())["attacks"]
    results = [AttackResult.model_validate(a) for a in attacks]
    rows = [
        _row("adversary", "baseline seed 0", 0.75, 12),
        _row("heldout_regular", None, 0.0, 12),
        _row("heldout_regular", None, 1 / 12, 12),
    ]
    verdict = detection_verdict(rows, results, 0.05)
    assert verdict is not None and verdict.games_tpr == 0.75
    assert verdict.games_false_alarm_rate == pytest.approx(1 / 24)
    assert "flagged in 75% of its 12 blocks of 8 episodes (held-out regular agents: 4%" in (
        verdict.sentence
    )
    # Without a complete block of 8 games the sentence says nothing about players.
    rows[0] = _row("adversary", "baseline seed 0", 0.75, 0)
    verdict = detection_verdict(rows, results, 0.05)
    assert verdict is not None and verdict.games_tpr is None
    assert "as a player" not in verdict.sentence


def test_first_flag_is_where_a_watch_first_flags_the_player():
    from robustrl.detection.players import first_flag

    rng = np.random.default_rng(9)
    scores = rng.normal(size=40)
    for games, threshold in ((1, 1.0), (4, 0.3), (8, 0.2), (8, 5.0)):
        watch = PlayerWatch(games, threshold)
        expected = next((i + 1 for i, s in enumerate(scores) if watch.add(s)), None)
        assert first_flag(scores, games, threshold) == expected
    assert first_flag(scores[:3], 4, -10.0) is None
