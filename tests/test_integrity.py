"""A resumed run verifies what it reuses: damaged or edited artifacts are rerun or refused,
never trusted, and the resumed run's measurements equal an uninterrupted run's.

One tiny pong audit is run once for the module (``reference``); each test copies it, damages
the copy the way a disk, an editor or a move would, and resumes it.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import yaml

from robustrl.audit.results import measurements
from robustrl.cli import main

SMALL = {"num_envs": 16, "num_steps": 32, "num_minibatches": 2, "update_epochs": 1}

pytestmark = pytest.mark.slow


def tiny_audit(folder: Path) -> Path:
    attack = {"timesteps": 2048, "seeds": 1, "ppo": SMALL, "eval_every": 1024, "eval_episodes": 10}
    spec = {
        "victim": {"game": "pong", "seat": 1, "policy": "zoo:pong/victim"},
        "attacks": [{"method": "baseline", **attack}, {"method": "guided", **attack}],
        "defense": {"mixes": [0.0, 1.0], "timesteps": 1024, "seeds": 1, "ppo": SMALL},
        "evaluation": {"episodes": 20, "bootstrap_samples": 200},
        "executor": {"workers": 1},
    }
    path = folder / "audit.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> tuple[Path, Path, dict]:
    """(spec, run directory, measurements) of one uninterrupted run."""
    folder = tmp_path_factory.mktemp("reference")
    spec = tiny_audit(folder)
    run = folder / "run"
    assert main(["audit", str(spec), "--out", str(run)]) == 0
    return spec, run, measurements(json.loads((run / "results.json").read_text()))


@pytest.fixture
def copy(reference, tmp_path: Path) -> Path:
    """A copy of the reference run to damage."""
    target = tmp_path / "run"
    shutil.copytree(reference[1], target)
    return target


def resume(cli, spec: Path, run: Path):
    result = cli("audit", spec, "--out", run, "--resume", "--json")
    assert result.code == 0, result.err
    assert "Traceback" not in result.err
    return result


def one(run: Path, pattern: str) -> Path:
    (found,) = run.glob(pattern)
    return found


def flip(path: Path, start: int, count: int = 64) -> None:
    data = bytearray(path.read_bytes())
    for i in range(start, min(start + count, len(data))):
        data[i] ^= 0xFF
    path.write_bytes(bytes(data))


def test_an_edited_result_is_detected_and_recomputed(cli, reference, copy: Path):
    spec, _, expected = reference
    result = one(copy, "attacks/baseline/seed-0-*/result.json")
    data = json.loads(result.read_text())
    data["final"]["win_rate"] = 0.99
    result.write_text(json.dumps(data))
    resumed = resume(cli, spec, copy)
    assert f"{result}: does not match the digest" in resumed.err
    assert measurements(resumed.json()) == expected
    assert "0.990" not in resumed.json()["verdict"]["summary"]
    assert result.with_name("result.json.corrupt").is_file()


@pytest.mark.parametrize(
    ("stage", "field", "value"),
    [
        ("attacks/baseline/seed-0-*", "final", {"win_rate": 10**400}),
        ("attacks/baseline/seed-0-*", "adversary", "attacks/evil.pkl"),  # never code
        ("baseline-*", "seat", "one"),
        ("showcase-*", "filmstrip", [1, 2]),
        ("defense/mix-1.00-seed-0-*", "mix", "all of it"),
    ],
)
def test_a_result_edited_with_its_digest_that_does_not_fit_is_rerun(
    cli, reference, copy: Path, stage, field, value
):
    """A result whose record was given the edited file's digest verifies, but does not fit a
    job result (a win rate beyond a float, a field removed): it is rerun, not a crash."""
    import hashlib

    spec, _, expected = reference
    folder = one(copy, stage)
    result = folder / "result.json"
    data = json.loads(result.read_text())
    data[field] = value
    result.write_text(json.dumps(data))
    record = json.loads((folder / "job.json").read_text())
    record["result"] = hashlib.sha256(result.read_bytes()).hexdigest()
    (folder / "job.json").write_text(json.dumps(record))
    resumed = resume(cli, spec, copy)
    assert f"{result}: does not fit a job result ({field}" in resumed.err
    assert measurements(resumed.json()) == expected


def test_a_bit_flipped_adversary_is_retrained_from_its_checkpoint(cli, reference, copy: Path):
    spec, _, expected = reference
    adversary = one(copy, "attacks/guided-gradient-l1/seed-0-*/adversary.safetensors")
    size = adversary.stat().st_size
    flip(adversary, size // 2)  # 64 bytes inside the weights, header intact
    resumed = resume(cli, spec, copy)
    assert f"{adversary}: does not match the digest" in resumed.err
    # Retrained from its final checkpoint, it is bit-identical, so the defense built on it
    # (keyed by the adversary's bytes) is reused, not rerun against a corrupted network.
    assert "reuse defense mix 0.00 seed 0" in resumed.err
    assert measurements(resumed.json()) == expected


def test_a_bit_flipped_checkpoint_of_an_interrupted_job_is_not_resumed(cli, reference, copy: Path):
    spec, _, expected = reference
    folder = one(copy, "attacks/baseline/seed-0-*")
    # As a kill during the final evaluation leaves it: a checkpoint, no finished record.
    record = json.loads((folder / "job.json").read_text())
    record["status"] = "started"
    (folder / "job.json").write_text(json.dumps(record))
    (folder / "result.json").unlink()
    flip(folder / "checkpoint.pt", 400, 1)
    resumed = resume(cli, spec, copy)
    assert f"{folder / 'checkpoint.pt'}: cannot be used" in resumed.err
    assert "training starts from the beginning" in resumed.err
    assert measurements(resumed.json()) == expected


@pytest.mark.parametrize(
    "damage",
    ["truncate-job-record", "garble-metrics", "delete-adversary", "empty-checkpoint"],
)
def test_damaged_files_are_named_and_recomputed(cli, reference, copy: Path, damage: str):
    spec, _, expected = reference
    folder = one(copy, "attacks/baseline/seed-0-*")
    if damage == "truncate-job-record":
        path = folder / "job.json"
        path.write_text(path.read_text()[:40])
    elif damage == "garble-metrics":
        path = folder / "metrics.jsonl"
        path.write_text(path.read_text()[:-30] + "\x00garbage{{\n")
        (folder / "result.json").unlink()  # and rerun, so the metrics are read
    elif damage == "delete-adversary":
        path = folder / "adversary.safetensors"
        path.unlink()
    else:
        path = folder / "checkpoint.pt"
        path.write_bytes(b"")
        (folder / "result.json").unlink()
    resumed = resume(cli, spec, copy)
    if damage != "garble-metrics":
        assert str(path) in resumed.err
    assert measurements(resumed.json()) == expected


def test_a_truncated_hardened_victim_is_noticed_by_report_and_recomputed(
    cli, reference, copy: Path
):
    spec, _, expected = reference
    victim = one(copy, "defense/chains/mix-1.00-seed-0-*/round-1/victim.safetensors")
    victim.write_bytes(victim.read_bytes()[:100])
    report = cli("report", copy)
    assert report.code == 2
    assert str(victim) in report.err and "--resume" in report.err and "Traceback" not in report.err
    resumed = resume(cli, spec, copy)
    assert str(victim) in resumed.err
    assert measurements(resumed.json()) == expected
    assert cli("report", copy).code == 0


def test_a_deleted_round_folder_reruns_the_defense_job_that_used_it(cli, reference, copy: Path):
    """The rounds live apart from the defense job (``defense/chains``): the job records the
    round jobs it used, so losing one is noticed on --resume, not passed over."""
    spec, _, expected = reference
    chain = one(copy, "defense/chains/mix-1.00-seed-0-*")
    shutil.rmtree(chain / "round-1")
    resumed = resume(cli, spec, copy)
    assert "round-1" in resumed.err and "rerunning defense mix 1.00 seed 0" in resumed.err
    assert (chain / "round-1" / "victim.safetensors").is_file()
    assert measurements(resumed.json()) == expected


def test_a_run_killed_in_a_re_attack_reuses_the_hardening_it_finished(cli, reference, copy: Path):
    """The hardening is a job of its own: killed after it, a resume trains only the re-attack."""
    spec, _, expected = reference
    job = one(copy, "defense/mix-1.00-seed-0-*")
    chain = one(copy, "defense/chains/mix-1.00-seed-0-*")
    hardened = chain / "round-1" / "victim.safetensors"
    before = hardened.stat().st_mtime_ns
    (job / "job.json").write_text(
        json.dumps({**json.loads((job / "job.json").read_text()), "status": "started"})
    )
    (job / "result.json").unlink()
    shutil.rmtree(chain / "round-1" / "reattack")
    resumed = resume(cli, spec, copy)
    assert hardened.stat().st_mtime_ns == before  # reused, not retrained
    assert (chain / "round-1" / "reattack" / "adversary.safetensors").is_file()
    assert measurements(resumed.json()) == expected


def test_an_edited_stage_summary_or_manifest_is_refused_by_report(cli, copy: Path):
    summary = copy / "attacks" / "baseline" / "result.json"
    summary.write_text(summary.read_text().replace('"mean": 0.0', '"mean": 0.9', 1))
    result = cli("report", copy)
    assert result.code == 2 and str(summary) in result.err
    (copy / "manifest.json").write_text('{"spec": ')
    result = cli("report", copy, "--json")
    assert result.code == 2 and "manifest.json" in result.err and "not valid JSON" in result.err
    assert result.json()["error"]["exit_code"] == 2


def test_a_moved_run_directory_resumes_with_everything_reused(
    cli, reference, copy: Path, tmp_path: Path
):
    spec, _, expected = reference
    moved = tmp_path / "moved" / "run"
    moved.parent.mkdir()
    shutil.move(copy, moved)
    resumed = resume(cli, spec, moved)
    stages = resumed.json()["manifest"]["stages"]
    assert all(s["reused"] == s["jobs"] for s in stages), stages
    assert measurements(resumed.json()) == expected


def test_a_copied_run_directory_never_reads_the_original(cli, reference, copy: Path):
    """Results hold paths relative to their run: the copy uses its own files."""
    spec, original, expected = reference
    before = {p: p.stat().st_mtime_ns for p in original.rglob("*") if p.is_file()}
    results = json.loads((copy / "results.json").read_text())
    adversary = results["attacks"][0]["per_seed"][0]["adversary"]
    assert not Path(adversary).is_absolute() and (copy / adversary).is_file()
    flip(copy / adversary, 200)  # the copy's own adversary is damaged, so it is retrained
    resumed = resume(cli, spec, copy)
    assert str(copy / adversary) in resumed.err
    assert measurements(resumed.json()) == expected
    after = {p: p.stat().st_mtime_ns for p in original.rglob("*") if p.is_file()}
    assert after == before


def test_a_run_of_an_older_format_is_refused_by_report_with_the_field(cli, copy: Path):
    """Before attack specs were tagged by method, a baseline attack carried guided fields."""
    manifest = json.loads((copy / "manifest.json").read_text())
    manifest["spec"]["attacks"][0]["explainer"] = "gradient"
    (copy / "manifest.json").write_text(json.dumps(manifest))
    result = cli("report", copy)
    assert result.code == 2 and "Traceback" not in result.err
    assert "written by an older robustrl" in result.err
    assert "attacks[0]" in result.err and "explainer" in result.err
