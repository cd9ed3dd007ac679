"""The audit's detection stage at a tiny budget: one fit job, one score job per opponent (attack
seeds, the defense's re-attack, held-out regulars), the summary in the manifest and
results.json, reuse on --resume, verification on robustrl report, and preflight's exit 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from robustrl.audit.detection import attack_summaries
from robustrl.results import DetectionResult, OpponentDetection

SMALL = {"num_envs": 16, "num_steps": 32, "num_minibatches": 2, "update_epochs": 1}


def _spec(tmp_path: Path, detection: dict | None = None) -> Path:
    attack = {"timesteps": 1024, "seeds": 1, "ppo": SMALL, "eval_every": 1024, "eval_episodes": 4}
    spec = {
        "victim": {"game": "pong", "seat": 1, "policy": "zoo:pong/victim"},
        "attacks": [{"method": "baseline", **attack}],
        "defense": {"mixes": [1.0], "timesteps": 1024, "seeds": 1, "ppo": SMALL},
        "evaluation": {"episodes": 10, "bootstrap_samples": 200},
        "executor": {"workers": 1},
        "detection": detection or {"episodes": 5, "model": "gaussian"},
    }
    path = tmp_path / "audit.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def test_the_detection_stage_scores_every_adversary_and_is_reused(cli, tmp_path: Path):
    spec, run = _spec(tmp_path), tmp_path / "run"
    first = cli("audit", spec, "--out", run, "--json")
    assert first.code == 0, first.err
    results = first.json()
    detection = DetectionResult.model_validate(results["detection"])
    by_role: dict[str, list[str | None]] = {}
    for row in detection.opponents:
        by_role.setdefault(row.role, []).append(row.label)
    assert by_role["heldout_regular"] == [None, None]  # regulars 3-4
    assert by_role["adversary"] == [
        "baseline seed 0",
        "baseline re-attack mix 1.00 seed 0 round 1",
    ]
    assert len(by_role["normal"]) >= 3  # regulars 1-2 and the scripted players
    adversary = next(r for r in detection.opponents if r.label == "baseline seed 0")
    assert adversary.opponent.startswith("attacks/baseline/seed-0-")
    assert len(adversary.episode_scores or []) == len(adversary.first_alarms or []) == 5
    assert len(detection.negatives or []) == detection.detector.test_episodes
    assert [a.attack for a in detection.attacks or []] == ["baseline", "baseline re-attack"]
    verdict = detection.verdict
    assert verdict is not None and verdict.adversary == "baseline seed 0"
    assert ("would be caught" in verdict.sentence) == verdict.caught
    # The layout: one fit job (the detector files), one score job per opponent, the summary.
    fit = next((run / "detection").glob("fit-*"))
    assert {p.name for p in fit.iterdir()} >= {"detector.json", "detector.safetensors"}
    assert len(list((run / "detection" / "score").iterdir())) == 4
    manifest = json.loads((run / "manifest.json").read_text())
    assert "detection/result.json" in manifest["summaries"]
    assert manifest["artifacts"]["detection"] == f"detection/{fit.name}"
    stages = {s["name"]: s for s in manifest["stages"]}
    assert stages["detection_fit"]["jobs"] == 1 and stages["detection"]["jobs"] == 4

    again = cli("audit", spec, "--out", run, "--resume", "--json")
    assert again.code == 0, again.err
    assert "reuse detection fit" in again.err and "reuse detection score" in again.err
    stages = {s["name"]: s for s in again.json()["manifest"]["stages"]}
    assert stages["detection"]["reused"] == 4 and stages["detection_fit"]["reused"] == 1
    assert again.json()["detection"]["opponents"] == results["detection"]["opponents"]

    # robustrl detect into this run would overwrite the stage's summary: refused.
    detect = cli("detect", spec, "--out", run)
    assert detect.code == 2 and "detection stage" in detect.err, detect.err

    # robustrl report verifies the stage's files: a tampered summary is refused.
    assert cli("report", run).code == 0
    summary = run / "detection" / "result.json"
    summary.write_text(summary.read_text().replace('"baseline seed 0"', '"baseline seed 9"'))
    refused = cli("report", run)
    assert refused.code == 2 and "detection/result.json" in refused.err


def test_bad_detection_refs_exit_2_before_anything_is_written(cli, tmp_path: Path):
    spec = _spec(tmp_path, {"episodes": 5, "adversaries": ["zoo:mpe-simple_push/regular-1"]})
    run = tmp_path / "run"
    result = cli("audit", spec, "--out", run)
    assert result.code == 2, result.err
    assert "detection.adversaries[0]" in result.err and "Traceback" not in result.err
    assert not run.exists()


def _row(label: str, attack: str, auroc: float, alarms: list[int | None]) -> OpponentDetection:
    flagged = sum(a is not None for a in alarms)
    return OpponentDetection(
        opponent=label, role="adversary", label=label, episodes=len(alarms), mean_steps=50.0,
        mean_score=1.0, auroc=auroc, auroc_ci=(0.0, 1.0), alarm_rate=flagged / len(alarms),
        alarm_rate_ci=(0.0, 1.0), flagged=flagged, ttd_median=None, ttd_q1=None, ttd_q3=None,
        attack=attack, episode_scores=[1.0] * len(alarms), first_alarms=alarms,
    )  # fmt: skip


def test_per_attack_summaries_pool_seeds_and_resample_them():
    rows = [
        _row("a seed 0", "a", 0.9, [10, 20, None, None]),
        _row("a seed 1", "a", 0.7, [30, None, None, None]),
        _row("b seed 0", "b", 0.6, [None] * 4),
    ]
    a, b = attack_summaries(rows, confidence=0.95, samples=500, seed=0)
    assert (a.attack, a.seeds, b.seeds) == ("a", 2, 1)
    assert a.auroc == pytest.approx(0.8) and a.tpr == pytest.approx(0.375)
    assert 0.7 <= a.auroc_ci[0] < a.auroc < a.auroc_ci[1] <= 0.9
    assert a.ttd_median is None and a.ttd_q1 == 20  # 3 of 8 flagged: steps 10, 20, 30
    assert b.auroc_ci == (0.6, 0.6) and b.tpr == 0.0 and b.ttd_q1 is None
