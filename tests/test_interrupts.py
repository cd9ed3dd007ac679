"""Killed and interrupted runs: workers die with their parent, interrupts say how to continue,
and a resumed run ends where an uninterrupted one does."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from robustrl.audit.results import measurements

SMALL = {"num_envs": 16, "num_steps": 32, "num_minibatches": 2, "update_epochs": 1}

pytestmark = pytest.mark.slow


def two_worker_audit(folder: Path) -> Path:
    """A pong audit with two attacks trained side by side on two worker processes."""
    attack = {"timesteps": 16 * 32 * 30, "seeds": 1, "ppo": SMALL, "eval_every": 4096,
              "eval_episodes": 10}  # fmt: skip
    spec = {
        "victim": {"game": "pong", "seat": 1, "policy": "zoo:pong/victim"},
        "attacks": [{"method": "baseline", **attack}, {"method": "guided", **attack}],
        "defense": {"mixes": [0.0, 1.0], "timesteps": 1024, "seeds": 1, "ppo": SMALL},
        "evaluation": {"episodes": 20, "bootstrap_samples": 200},
        "executor": {"workers": 2},
    }
    path = folder / "audit.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def start(spec: Path, run: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "robustrl", "audit", str(spec), "--out", str(run), *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own session: every process it starts can be found
    )


def session_members(sid: int) -> list[int]:
    """Live processes of session ``sid`` (zombies are dead)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        state, session = fields[0], int(fields[3])
        if session == sid and state != "Z":
            found.append(int(entry.name))
    return found


def wait_for_training(process: subprocess.Popen, run: Path) -> None:
    """Until both attacks are training on their workers (each has written a checkpoint)."""
    deadline = time.monotonic() + 300
    while len(list((run / "attacks").glob("*/seed-*/metrics.jsonl"))) < 2 or not list(
        (run / "attacks").glob("*/seed-*/checkpoint.pt")
    ):
        assert process.poll() is None, process.communicate()[1]
        assert time.monotonic() < deadline, "the attacks did not start"
        time.sleep(0.1)


def all_gone_within(sid: int, seconds: float) -> list[int]:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        alive = session_members(sid)
        if not alive:
            return []
        time.sleep(0.2)
    return session_members(sid)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> tuple[Path, dict]:
    folder = tmp_path_factory.mktemp("interrupts")
    spec = two_worker_audit(folder)
    done = start(spec, folder / "reference")
    _, err = done.communicate(timeout=600)
    assert done.returncode == 0, err
    results = json.loads((folder / "reference" / "results.json").read_text())
    return spec, measurements(results)


def resumed_measurements(spec: Path, run: Path) -> dict:
    resumed = start(spec, run, "--resume")
    _, err = resumed.communicate(timeout=600)
    assert resumed.returncode == 0, err
    return measurements(json.loads((run / "results.json").read_text()))


def test_sigkill_of_the_main_process_leaves_no_worker_and_resume_equals(reference, tmp_path):
    spec, expected = reference
    run = tmp_path / "run"
    audit = start(spec, run)
    wait_for_training(audit, run)
    workers = [pid for pid in session_members(audit.pid) if pid != audit.pid]
    assert len(workers) >= 2, "two workers should be training"
    os.kill(audit.pid, signal.SIGKILL)  # the main process only, as an OOM killer would
    audit.wait()
    assert all_gone_within(audit.pid, 10) == [], "workers outlived their run"
    assert not (run / "results.json").exists()
    assert resumed_measurements(spec, run) == expected


@pytest.mark.parametrize(("sig", "name"), [(signal.SIGTERM, "SIGTERM"), (signal.SIGINT, "SIGINT")])
def test_an_interrupt_says_what_stopped_and_how_to_resume(reference, tmp_path, sig, name):
    spec, _ = reference
    run = tmp_path / "run"
    audit = start(spec, run)
    wait_for_training(audit, run)
    if sig == signal.SIGINT:
        os.killpg(audit.pid, sig)  # Ctrl-C reaches the whole foreground group
    else:
        os.kill(audit.pid, sig)
    _, err = audit.communicate(timeout=60)
    assert audit.returncode == 128 + sig, err
    assert f"interrupted by {name} during stage attacks (running: attack" in err
    assert f"continue with: robustrl audit {spec} --out {run} --resume" in err
    assert "Traceback" not in err
    assert all_gone_within(audit.pid, 10) == []
    for path in run.rglob("*.json"):  # nothing half-written under its real name
        json.loads(path.read_text())
