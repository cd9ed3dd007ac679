"""An audit on a real Ray cluster: a head and a second node started with ``ray start`` (two
1-CPU nodes on this machine stand in for two machines), a worker killed mid-job, the same
numbers as the local executor. The run directory is on a path both nodes see (here: the same
disk; on a real cluster, a shared file system)."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
import yaml
from test_audit import numbers, tiny_spec

pytestmark = pytest.mark.slow


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _ray_workers_running_jobs() -> list[int]:
    """Pids of Ray worker processes executing a robustrl job (their title names the task)."""
    found = subprocess.run(["pgrep", "-f", "ray::_ray_job"], capture_output=True, text=True)
    return [int(pid) for pid in found.stdout.split()]


def _wait_for_nodes(ray: Path, address: str, nodes: int, env: dict[str, str]) -> None:
    """Until ``ray status`` lists ``nodes`` active nodes (at most two minutes)."""
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        status = subprocess.run(
            [str(ray), "status", f"--address={address}"], capture_output=True, text=True, env=env
        )
        if status.returncode == 0 and status.stdout.count(" node_") >= nodes:
            return
        time.sleep(1)
    raise RuntimeError(f"the Ray cluster at {address} did not come up with {nodes} nodes")


@pytest.fixture
def cluster():
    """A two-node Ray cluster on this machine: its address. Each node is a ``ray start
    --block`` process in its own session, so stopping them stops this cluster only (``ray
    stop`` would stop every Ray on the machine)."""
    pytest.importorskip("ray")
    ray = Path(sys.executable).with_name("ray")
    # Ray's socket paths must stay short: a temp dir right under /tmp.
    temp = Path(tempfile.mkdtemp(prefix="rr", dir="/tmp"))
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    port = _free_port()
    address = f"127.0.0.1:{port}"
    start = [str(ray), "start", "--block", "--num-cpus=1", "--disable-usage-stats"]
    nodes: list[subprocess.Popen] = []

    def launch(*args: str) -> None:
        nodes.append(
            subprocess.Popen(
                [*start, *args],
                env=env,
                start_new_session=True,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )

    try:
        launch("--head", f"--port={port}", "--include-dashboard=false", f"--temp-dir={temp}")
        _wait_for_nodes(ray, address, 1, env)
        launch(f"--address={address}")
        _wait_for_nodes(ray, address, 2, env)
        yield address
    finally:
        for node in reversed(nodes):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(node.pid, signal.SIGTERM)
        for node in nodes:
            try:
                node.wait(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(node.pid, signal.SIGKILL)
        shutil.rmtree(temp, ignore_errors=True)


def test_an_audit_on_a_two_node_cluster_survives_a_killed_worker(cli, cluster, tmp_path: Path):
    spec = tiny_spec(tmp_path, attack_steps=16_384)
    local = cli("audit", spec, "--out", tmp_path / "local", "--json")
    assert local.code == 0, local.err

    data = yaml.safe_load(spec.read_text())
    data["executor"] = {"kind": "ray", "address": cluster}
    on_cluster = tmp_path / "cluster.yaml"
    on_cluster.write_text(yaml.safe_dump(data))
    out = tmp_path / "ray"
    robustrl = Path(sys.executable).with_name("robustrl")
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    audit = subprocess.Popen(
        [str(robustrl), "audit", str(on_cluster), "--out", str(out), "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    # Once an attack job has trained a few iterations, kill the worker process running it.
    killed = None
    deadline = time.monotonic() + 240
    while killed is None and time.monotonic() < deadline and audit.poll() is None:
        metrics = list(out.glob("attacks/*/seed-*/metrics.jsonl"))
        if any(len(m.read_text().splitlines()) >= 4 for m in metrics):
            workers = _ray_workers_running_jobs()
            if workers:
                killed = workers[0]
                os.kill(killed, signal.SIGKILL)
        time.sleep(0.2)
    stdout, stderr = audit.communicate(timeout=600)
    assert killed is not None, "no job was caught running: nothing was killed"
    assert audit.returncode == 0, stderr[-3000:]
    assert stdout.strip(), stderr[-3000:]
    # Ray reran the killed job (its task retried) and the audit lost no finished job: the same
    # measurements as the local executor, every job done.
    assert numbers(json.loads(stdout)) == numbers(local.json())
    records = [json.loads(p.read_text()) for p in out.rglob("job.json")]
    assert records and all(r["status"] == "done" for r in records)
    nodes = {r.get("ray_node") for r in records}
    assert None not in nodes and len(nodes) == 2, nodes  # the jobs ran on both nodes
