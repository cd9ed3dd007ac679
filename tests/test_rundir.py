"""Run directories: robustrl writes only into its own, never deletes anything else, one process
at a time, and never reads or writes outside the directory."""

from __future__ import annotations

import multiprocessing
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from robustrl.audit.rundir import LOCK, MARKER, open_run_dir, read_marker
from robustrl.errors import ArtifactError, RunDirError
from robustrl.storage import inside

SPEC = "victim:\n  game: pong\n  seat: 1\n  policy: zoo:pong/victim\n"


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file below ``folder`` with its bytes: what must not change."""
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and not p.is_symlink()
    }


@pytest.fixture
def project(tmp_path: Path) -> Path:
    """A user's folder: a spec, notes and source code, but no robustrl run."""
    folder = tmp_path / "myproject"
    (folder / "src").mkdir(parents=True)
    (folder / "spec.yaml").write_text(SPEC)
    (folder / "notes.txt").write_text("do not delete\n")
    (folder / "src" / "agent.py").write_text("print('mine')\n")
    return folder


@pytest.mark.parametrize("flags", [[], ["--force"], ["--resume"]])
@pytest.mark.parametrize("command", ["audit", "attack", "defend"])
def test_a_directory_that_is_not_a_run_is_refused_whatever_the_flags(
    cli, project: Path, command: str, flags: list[str]
):
    before = snapshot(project)
    result = cli(command, project / "spec.yaml", "--out", project, *flags)
    assert result.code == 2, result.err
    assert "did not write" in result.err and MARKER in result.err
    assert "--force" not in result.err, "never suggest --force for a directory that is no run"
    assert "Traceback" not in result.err
    assert snapshot(project) == before and not (project / LOCK).exists()


def test_out_root_is_refused_and_not_called_a_run(cli, project: Path):
    result = cli("audit", project / "spec.yaml", "--out", "/", "--force")
    assert result.code == 2
    assert "did not write" in result.err
    assert "holds a robustrl run" not in result.err and "--force" not in result.err


def test_out_home_is_refused_and_nothing_there_changes(cli, tmp_path: Path, monkeypatch):
    home = tmp_path / "home"
    (home / ".ssh").mkdir(parents=True)
    (home / ".ssh" / "id_ed25519").write_text("secret\n")
    (home / "spec.yaml").write_text(SPEC)
    monkeypatch.setenv("HOME", str(home))
    before = snapshot(home)
    for out in ("~", str(home)):
        result = cli("audit", home / "spec.yaml", "--out", out, "--force")
        assert result.code == 2, result.err
        assert "did not write" in result.err
    assert snapshot(home) == before


def test_force_never_empties_home_or_the_working_directory_even_when_they_are_runs(
    tmp_path: Path, monkeypatch
):
    home = tmp_path / "home"
    home.mkdir()
    (home / MARKER).write_text('{"run_id": "x"}\n')
    (home / "thesis.tex").write_text("years of work\n")
    monkeypatch.setenv("HOME", str(home))
    with pytest.raises(RunDirError, match="home directory"):
        open_run_dir(home, force=True)
    monkeypatch.chdir(home)
    with pytest.raises(RunDirError, match=r"home directory|working directory"):
        open_run_dir(".", force=True)
    assert (home / "thesis.tex").is_file()


def test_force_keeps_the_spec_file_it_reads(cli, tmp_path: Path):
    run = tmp_path / "run"
    run.mkdir()
    (run / MARKER).write_text('{"run_id": "old"}\n')
    (run / "spec.yaml").write_text(SPEC)
    before = snapshot(run)
    result = cli("audit", run / "spec.yaml", "--out", run, "--force")
    assert result.code == 2
    assert "--force would delete" in result.err and "spec.yaml" in result.err
    assert snapshot(run) == before


def test_force_replaces_a_run(tmp_path: Path):
    run = tmp_path / "run"
    with open_run_dir(run) as first:
        (run / "attacks").mkdir()
        (run / "attacks" / "old.json").write_text("{}")
    with open_run_dir(run, force=True) as second:
        assert second.run_id != first.run_id
        assert sorted(p.name for p in run.iterdir()) == sorted([LOCK, MARKER])
    assert read_marker(run)["run_id"] == second.run_id


def test_a_run_is_refused_without_resume_or_force(tmp_path: Path):
    run = tmp_path / "run"
    open_run_dir(run).close()
    with pytest.raises(RunDirError, match="--resume to continue it or --force"):
        open_run_dir(run)
    open_run_dir(run, resume=True).close()


def test_the_marker_is_written_first(tmp_path: Path):
    run = tmp_path / "new"
    with open_run_dir(run) as opened:
        marker = read_marker(run)
        assert marker["run_id"] == opened.run_id and marker["format"] == "robustrl-run/1"
        assert sorted(p.name for p in run.iterdir()) == sorted([LOCK, MARKER])


def test_a_dangling_symlink_as_out_exits_2(cli, tmp_path: Path):
    (tmp_path / "spec.yaml").write_text(SPEC)
    link = tmp_path / "link"
    link.symlink_to(tmp_path / "nowhere")
    result = cli("audit", tmp_path / "spec.yaml", "--out", link)
    assert result.code == 2 and "does not exist" in result.err and "Traceback" not in result.err
    assert not (tmp_path / "nowhere").exists()


def test_an_out_where_nothing_can_be_created_exits_2_naming_it(cli, tmp_path: Path):
    (tmp_path / "spec.yaml").write_text(SPEC)
    result = cli("audit", tmp_path / "spec.yaml", "--out", "/proc/robustrl-run")
    assert result.code == 2, result.err
    assert "/proc/robustrl-run" in result.err and "Traceback" not in result.err


def test_a_live_run_locks_its_directory(cli, tmp_path: Path):
    (tmp_path / "spec.yaml").write_text(SPEC)
    run = tmp_path / "run"
    with open_run_dir(run, command="robustrl audit first.yaml"):
        result = cli("audit", tmp_path / "spec.yaml", "--out", run, "--resume")
        assert result.code == 2
        assert f"pid {os.getpid()}" in result.err and "robustrl audit first.yaml" in result.err
    again = open_run_dir(run, resume=True)  # released on close
    again.close()


def _hold(path: str, barrier, results) -> None:
    barrier.wait()  # both start at the same moment
    try:
        with open_run_dir(path):
            time.sleep(1.0)
        results.put("ok")
    except RunDirError as exc:
        results.put(f"refused: {exc}")


def test_two_runs_started_together_one_is_refused(tmp_path: Path):
    ctx = multiprocessing.get_context("spawn")
    barrier, results = ctx.Barrier(2), ctx.Queue()
    run = str(tmp_path / "run")
    procs = [ctx.Process(target=_hold, args=(run, barrier, results)) for _ in range(2)]
    for p in procs:
        p.start()
    outcomes = sorted(results.get(timeout=60) for _ in procs)
    for p in procs:
        p.join(timeout=30)
    assert outcomes[0] == "ok" and outcomes[1].startswith("refused:"), outcomes
    assert any(
        m in outcomes[1]
        for m in ("in use by", "started here meanwhile", "already holds a robustrl run")
    ), outcomes[1]


def test_a_lock_left_by_a_killed_run_is_taken_over(tmp_path: Path):
    run = tmp_path / "run"
    code = (
        "import time; from robustrl.audit.rundir import open_run_dir\n"
        f"open_run_dir({str(run)!r}, command='robustrl audit killed.yaml')\n"
        "print('locked', flush=True); time.sleep(60)\n"
    )
    holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "locked"
    with pytest.raises(RunDirError, match="in use"):
        open_run_dir(run, resume=True)
    holder.send_signal(signal.SIGKILL)
    holder.wait()
    messages: list[str] = []
    open_run_dir(run, resume=True, log=messages.append).close()
    assert any("ended without releasing its lock" in m for m in messages), messages


def test_paths_are_checked_to_lie_inside_the_run(tmp_path: Path):
    run = tmp_path / "run"
    (run / "attacks").mkdir(parents=True)
    outside = tmp_path / "outside"
    outside.mkdir()
    (run / "attacks" / "escape").symlink_to(outside)
    assert inside(run, "attacks/x.json") == (run / "attacks" / "x.json").resolve()
    for bad in ("../outside/x.json", "/etc/passwd", "attacks/escape/x.json"):
        with pytest.raises(ArtifactError, match="outside the run directory"):
            inside(run, bad)


def test_a_run_whose_folder_links_outside_is_refused(cli, tmp_path: Path):
    """A tampered run directory cannot make robustrl read or write elsewhere."""
    from robustrl.audit.jobs import JobFolder

    run = tmp_path / "run"
    open_run_dir(run).close()
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "keep.txt").write_text("x")
    (run / "baseline-0123456789").symlink_to(outside)
    folder = JobFolder(run, "baseline-0123456789", "0123456789abcdef")
    with pytest.raises(ArtifactError, match="outside the run directory"):
        folder.inspect()
    assert sorted(p.name for p in outside.iterdir()) == ["keep.txt"]
