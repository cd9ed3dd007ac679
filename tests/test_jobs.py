"""The job helper and checkpoints: nothing is reused or resumed unless it verifies."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import pytest
import torch

from robustrl.audit.jobs import JOB, RESULT, JobFolder, policy_identity, run_job
from robustrl.errors import RunDirError, SpecError, StorageError
from robustrl.rl import checkpoint


def make_job(root: Path, key: str = "k" * 64) -> JobFolder:
    return JobFolder(root, "jobs/one", key, "a test job")


def compute_into(folder: JobFolder, value: int):
    def compute() -> dict:
        (folder.path / "weights.bin").write_bytes(bytes([value]) * 100)
        return {"value": value}

    return compute


def test_a_finished_job_is_reused_only_while_it_verifies(tmp_path: Path):
    folder = make_job(tmp_path)
    assert folder.inspect().state == "new"
    assert run_job(folder, compute_into(folder, 1)) == {"value": 1}
    record = json.loads((folder.path / JOB).read_text())
    assert record["status"] == "done" and set(record["artifacts"]) == {"weights.bin"}
    calls = []
    assert run_job(folder, lambda: calls.append(1) or {"value": 2}) == {"value": 1}
    assert not calls, "a verified job is not recomputed"
    (folder.path / "weights.bin").write_bytes(b"\x00" * 100)  # damaged
    found = folder.inspect()
    assert found.state == "started"
    assert [(p.name, why) for p, why in found.problems] == [
        ("weights.bin", "does not match the digest recorded when the job finished")
    ]
    logged: list[str] = []
    assert run_job(folder, compute_into(folder, 3), log=logged.append) == {"value": 3}
    assert "weights.bin" in logged[0] and "rerunning a test job" in logged[0]
    assert (folder.path / "weights.bin.corrupt").is_file()  # moved aside, not lost


@pytest.mark.parametrize(
    "damage",
    [
        lambda f: (f / RESULT).write_text('{"value": 0.99}'),  # edited
        lambda f: (f / RESULT).write_text('{"val'),  # truncated
        lambda f: (f / "weights.bin").unlink(),  # deleted
        lambda f: (f / JOB).write_text("{garbled"),  # a garbled job record
        lambda f: (f / JOB).write_text("[]"),  # a malformed one
    ],
)
def test_every_kind_of_damage_reruns_the_job(tmp_path: Path, damage):
    folder = make_job(tmp_path)
    run_job(folder, compute_into(folder, 1))
    damage(folder.path)
    assert folder.inspect().state == "started"
    assert run_job(folder, compute_into(folder, 5), log=lambda m: None) == {"value": 5}
    assert folder.inspect().state == "done"


@pytest.mark.parametrize("artifacts", [10**12, {"weights.bin": 7}, ["weights.bin"]])
def test_a_malformed_record_of_a_used_job_reruns_the_job_that_used_it(tmp_path: Path, artifacts):
    """A job that used another's result verifies that job's record as it verifies its own: a
    record whose fields have the wrong types is named as malformed (it used to raise a
    TypeError, exit 1)."""
    used = make_job(tmp_path)
    run_job(used, compute_into(used, 1))
    later = JobFolder(tmp_path, "jobs/two", "c" * 64, "a later job", uses=("jobs/one",))
    run_job(later, lambda: {"value": 2})
    assert later.inspect().state == "done"
    record = json.loads((used.path / JOB).read_text())
    (used.path / JOB).write_text(json.dumps({**record, "artifacts": artifacts}))
    found = later.inspect()
    assert found.state == "started"
    assert [(p.parent.name, p.name, why) for p, why in found.problems] == [
        ("one", JOB, "the job record is malformed")
    ]


def test_a_folder_of_another_job_is_refused(tmp_path: Path):
    run_job(make_job(tmp_path, "a" * 64), lambda: {})
    with pytest.raises(RunDirError, match="other settings"):
        make_job(tmp_path, "b" * 64).inspect()


def test_a_killed_job_is_not_finished_until_its_digests_are_recorded(tmp_path: Path):
    folder = make_job(tmp_path)
    folder.claim()
    (folder.path / RESULT).write_text('{"value": 1}')  # killed between result and record
    assert folder.inspect().state == "started"


def test_policy_identity_is_the_content_not_the_path(tmp_path: Path, victim_file: Path):
    import shutil

    moved = tmp_path / "elsewhere" / "victim.safetensors"
    moved.parent.mkdir()
    shutil.copy(victim_file, moved)
    shutil.copy(victim_file.with_suffix(".json"), moved.with_suffix(".json"))
    assert policy_identity(str(victim_file)) == policy_identity(str(moved))
    data = bytearray(moved.read_bytes())
    data[-1] ^= 1
    moved.write_bytes(bytes(data))
    assert policy_identity(str(victim_file)) != policy_identity(str(moved))
    assert policy_identity("zoo:pong/victim")["sha256"]


def test_checkpoints_verify_their_digest_and_fall_back_to_the_previous(tmp_path: Path):
    path = tmp_path / "checkpoint.pt"
    checkpoint.save(path, {"iteration": 1, "w": torch.ones(3)})
    checkpoint.save(path, {"iteration": 2, "w": torch.ones(3) * 2})
    assert checkpoint.load(path)["iteration"] == 2
    data = bytearray(path.read_bytes())
    data[-20] ^= 0x01  # one bit flipped in the payload
    path.write_bytes(bytes(data))
    logged: list[str] = []
    state = checkpoint.load(path, log=logged.append)
    assert state is not None and state["iteration"] == 1
    assert "do not match its digest" in logged[0] and "previous" in logged[0]
    checkpoint.previous_path(path).write_bytes(b"")  # and the previous one empty
    assert checkpoint.load(path, log=logged.append) is None
    assert "starts from the beginning" in logged[-1]


def test_a_checkpoint_of_other_settings_or_with_nan_weights_is_not_resumed(tmp_path: Path):
    path = tmp_path / "checkpoint.pt"
    checkpoint.save(path, {"policy": {"w": torch.tensor([1.0, float("nan")])}})

    def check(state):
        checkpoint.finite_tensors(state["policy"], "policy")

    logged: list[str] = []
    assert checkpoint.load(path, check, log=logged.append) is None
    assert "policy.w holds NaN or infinity" in logged[0]


def test_an_old_torch_checkpoint_is_not_trusted(tmp_path: Path):
    path = tmp_path / "checkpoint.pt"
    torch.save({"iteration": 3}, path)
    assert checkpoint.load(path, log=lambda m: None) is None


def test_errors_survive_the_trip_back_from_a_worker():
    import errno

    spec = pickle.loads(pickle.dumps(SpecError(["a: x", "b: y"], file="f.yaml")))
    assert spec.problems == ["a: x", "b: y"] and spec.file == "f.yaml"
    full = StorageError("/run/x", OSError(errno.ENOSPC, "No space left on device"))
    back = pickle.loads(pickle.dumps(full))
    assert back.path == "/run/x" and str(back) == str(full) and back.exit_code == 2
