"""TensorBoard event files beside every training job's metrics.jsonl, read back by
TensorBoard's own reader (skipped when the ``tensorboard`` extra is not installed)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from robustrl.audit.jobs import artifact_digests
from robustrl.rl.tensorboard import EVENTS_PREFIX, EventLog, scalars

pytest.importorskip("tensorboard")

SPEC = (
    "victim: {game: pong, seat: 1, policy: zoo:pong/victim}\n"
    "attacks: [{method: baseline, timesteps: 4096, seeds: 1, eval_every: 100000, "
    "eval_episodes: 4, ppo: {num_envs: 8, num_steps: 128}}]\n"
    "defense: null\n"
)


def _read_events(folder: Path) -> dict[str, list[tuple[int, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    accumulator = EventAccumulator(str(folder), size_guidance={"scalars": 0})
    accumulator.Reload()
    return {
        tag: [(e.step, e.value) for e in accumulator.Scalars(tag)]
        for tag in accumulator.Tags()["scalars"]
    }


def _metrics(folder: Path) -> list[dict]:
    return [json.loads(line) for line in (folder / "metrics.jsonl").read_text().splitlines()]


def test_a_tiny_attack_writes_the_metrics_as_tensorboard_scalars(cli, tmp_path: Path):
    spec = tmp_path / "attack.yaml"
    spec.write_text(SPEC)
    out = tmp_path / "run"
    result = cli("attack", spec, "--out", out)
    assert result.code == 0, result.err
    assert f"tensorboard --logdir {out}" in result.err
    (job,) = [p.parent for p in out.glob("attacks/*/seed-*/metrics.jsonl")]
    assert len(list(job.glob(f"{EVENTS_PREFIX}*"))) == 1
    metrics = _metrics(job)
    events = _read_events(job)
    assert len(metrics) == 4  # 4096 steps / (8 x 128)
    every = {key for m in metrics for key in scalars(m)}
    assert set(events) == every and {"win_rate", "sps"} <= every  # every scalar, nothing else
    for key, points in events.items():
        expected = [(m["timesteps"], np.float32(scalars(m)[key])) for m in metrics if key in m]
        assert [(step, np.float32(value)) for step, value in points] == expected, key
    # The job's artifact verification ignores event files (a log, like metrics.jsonl).
    assert not any(name.startswith(EVENTS_PREFIX) for name in artifact_digests(job))


def test_a_resumed_log_is_rewritten_from_the_kept_metrics(tmp_path: Path):
    lines = [{"iteration": i, "timesteps": 100 * i, "win_rate": i / 10} for i in (1, 2, 3)]
    log = EventLog.open(tmp_path, lines)
    assert log is not None
    log.add({"iteration": 4, "timesteps": 400, "win_rate": 0.4, "note": "text", "ok": True})
    log.close()
    # A resume keeps iterations 1-2 (the checkpoint) and trains iteration 3 again.
    log = EventLog.open(tmp_path, lines[:2])
    assert log is not None
    log.add({"iteration": 3, "timesteps": 300, "win_rate": 0.5, "nan": float("nan")})
    log.close()
    assert len(list(tmp_path.glob(f"{EVENTS_PREFIX}*"))) == 1
    events = _read_events(tmp_path)
    assert set(events) == {"win_rate"}
    assert [(s, round(v, 6)) for s, v in events["win_rate"]] == [(100, 0.1), (200, 0.2), (300, 0.5)]


def test_the_hint_is_printed_only_once_the_spec_has_passed_its_checks(cli, tmp_path: Path):
    spec = tmp_path / "attack.yaml"
    spec.write_text(SPEC.replace("zoo:pong/victim", "zoo:pong/no-such-agent"))
    result = cli("attack", spec, "--out", tmp_path / "run")
    assert result.code == 2 and "no-such-agent" in result.err
    assert "tensorboard" not in result.err and not (tmp_path / "run").exists()
