"""Jobs on disk: content-keyed folders, claimed once, reused only after verification.

Every job of a run (a baseline evaluation, an adversary seed, a hardened victim, a showcase) is
a pure function of its inputs and lives in a folder of the run directory named by the content
hash of those inputs. This module is the one place that decides whether a job's folder may be
reused:

1. *claim*: ``job.json`` records the job's key; a folder that holds another job is refused.
2. *reuse*: a finished job's ``job.json`` records the sha256 of ``result.json`` and of every
   artifact the job wrote. A finished job is reused only when every digest matches; a missing,
   truncated or edited file is moved aside (``NAME.corrupt``), said in the log, and the job runs
   again, continuing from its last checkpoint (checkpoints verify their own digest).
3. *write*: results and artifacts are written atomically (:mod:`robustrl.storage`); a job counts
   as finished only once its digests are recorded, so a run killed at any moment is either
   reused whole or rerun.

Paths inside results are relative to the run directory, so a run directory can be moved or
copied and resumed.
"""

from __future__ import annotations

import json
import os
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ValidationError

from robustrl._version import __version__
from robustrl.errors import ArtifactError, RunDirError
from robustrl.rl.tensorboard import EVENTS_PREFIX
from robustrl.specs import PolicyRef, VictimSpec
from robustrl.storage import (
    TMP_SUFFIX,
    inside,
    notice,
    read_json,
    relative_to_root,
    replace,
    sha256_bytes,
    sha256_file,
    storage_errors,
    write_json,
)

JOB = "job.json"
RESULT = "result.json"
JOB_FORMAT = "robustrl-job/1"
QUARANTINE_SUFFIX = ".corrupt"
#: Files that change while a job runs and are not among its finished artifacts. Checkpoints
#: carry their own digest; metrics are a log, read tolerantly.
VOLATILE = frozenset({JOB, RESULT, "checkpoint.pt", "checkpoint.prev.pt", "metrics.jsonl"})

Log = Callable[[str], None]
#: The Ray node this process runs jobs on (set by the Ray executor's task; recorded in job.json).
RAY_NODE: dict[str, str | None] = {"id": None}


def content_key(payload: Any) -> str:
    """sha256 of the canonical JSON of ``payload``."""
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=str)
    return sha256_bytes(text.encode())


def policy_identity(ref: PolicyRef | str) -> dict[str, Any]:
    """What a policy *is*, for job keys: file-based policies by the bytes of their files.

    Keying by content rather than by path means a moved run directory keeps its keys, and a
    policy file replaced at the same path is never mistaken for the old one.
    """
    from robustrl.policies.io import card_path

    ref = ref if isinstance(ref, PolicyRef) else PolicyRef.model_validate(ref)
    kind = ref.kind
    if kind == "zoo":
        from robustrl.policies.zoo import get_agent

        weights = get_agent(ref.ref).weights
        return {"zoo": ref.ref, "sha256": sha256_file(weights)}
    path = ref.path
    if path is None:  # scripted players and Python entry points: the name is all there is
        return {"ref": ref.ref, "kind": kind}
    identity: dict[str, Any] = {"kind": kind, "sha256": _digest_or_missing(path)}
    if kind == "safetensors":
        identity["card"] = _card_identity(card_path(path))
    if kind == "mixture" and path.is_file():  # and what it mixes, by their bytes
        from robustrl.policies.mixture import read_mixture

        identity["members"] = [policy_identity(m) for m in read_mixture(path).members]
    return identity


def _digest_or_missing(path: Path) -> str | None:
    return sha256_file(path) if path.is_file() else None


#: The parts of a policy card that decide how the policy plays (not when or how it was made).
_CARD_PLAY_FIELDS = ("architecture", "game", "seat", "observation_shape", "action")


def _card_identity(path: Path) -> str | None:
    try:
        card = read_json(path, "policy card")
    except ArtifactError:
        return None
    if not isinstance(card, dict):
        return None
    return content_key({k: card.get(k) for k in _CARD_PLAY_FIELDS})


def victim_identity(victim: VictimSpec) -> dict[str, Any]:
    """The victim's spec with its policy replaced by :func:`policy_identity`."""
    data = victim.model_dump(mode="json")
    data["policy"] = policy_identity(victim.policy)
    return data


@dataclass
class Inspection:
    """What :meth:`JobFolder.inspect` found: a reusable result, or why the job must run."""

    state: Literal["new", "started", "done"]
    result: dict[str, Any] | None = None
    #: Files that failed verification, with what was wrong.
    problems: list[tuple[Path, str]] = field(default_factory=list)


def _well_formed(record: dict[str, Any]) -> bool:
    """Whether a finished job's record has the fields verification reads, of the right types:
    ``result`` a digest and ``artifacts`` a mapping of file to digest."""
    artifacts = record.get("artifacts") or {}
    return (
        isinstance(record.get("result"), str)
        and isinstance(artifacts, dict)
        and all(isinstance(digest, str) for digest in artifacts.values())
    )


@dataclass(frozen=True)
class JobFolder:
    """The folder of one job: ``root/rel``, claimed by the job whose content key is ``key``."""

    root: Path
    rel: str
    key: str
    what: str = "a job"
    #: Folders (relative to ``root``) of other jobs whose results this one's relies on (a
    #: defense job's rounds): the finished jobs in them are recorded when it finishes and
    #: verified with it, so a damaged or missing one reruns this job too.
    uses: tuple[str, ...] = ()

    @property
    def path(self) -> Path:
        """The folder (checked to lie inside the run directory)."""
        return inside(self.root, self.rel)

    def relative(self, path: str | Path) -> str:
        """``path`` relative to the run directory, as results store it."""
        return relative_to_root(self.root, path)

    def resolve(self, rel: str | Path) -> Path:
        """A path stored in a result, resolved inside the run directory."""
        return inside(self.root, rel)

    def child(self, rel: str, key: str, what: str) -> JobFolder:
        """A job nested in this one's folder (the re-attack of a defense job)."""
        return JobFolder(self.root, f"{self.rel}/{rel}", key, what)

    # -- verification --------------------------------------------------------------------------

    def inspect(self) -> Inspection:
        """Decide, without changing anything, whether the job is finished and intact."""
        folder = self.path
        marker = folder / JOB
        if not marker.is_file():
            return Inspection("new" if not folder.exists() else "started")
        try:
            record = read_json(marker, "job record")
        except ArtifactError as exc:
            return Inspection("started", problems=[(marker, str(exc).split(": ", 1)[-1])])
        if not isinstance(record, dict) or not isinstance(record.get("key"), str):
            return Inspection("started", problems=[(marker, "the job record is malformed")])
        if record["key"] != self.key:
            raise RunDirError(
                f"{folder}: holds {self.what} run with other settings (job "
                f"{record['key'][:12]}, now {self.key[:12]}); use another run directory or "
                "--force to replace this run"
            )
        if record.get("status") != "done":
            return Inspection("started")
        if not _well_formed(record):
            return Inspection("started", problems=[(marker, "the job record is malformed")])
        problems = self._verify(folder, record) + self._verify_used(record)
        if problems:
            return Inspection("started", problems=problems)
        return Inspection("done", result=read_json(folder / RESULT, "job result"))

    def _verify(self, folder: Path, record: dict[str, Any]) -> list[tuple[Path, str]]:
        expected = dict(record.get("artifacts") or {})
        expected[RESULT] = record.get("result")
        problems = []
        for rel, digest in sorted(expected.items()):
            path = inside(folder, rel)
            if not path.is_file():
                problems.append((path, "is missing"))
            elif sha256_file(path) != digest:
                problems.append((path, "does not match the digest recorded when the job finished"))
        return problems

    def _verify_used(self, record: dict[str, Any]) -> list[tuple[Path, str]]:
        """The finished jobs this one used (``used``: folder -> result digest), verified as
        :meth:`inspect` verifies this job's own files."""
        used = record.get("used") or {}
        if not isinstance(used, dict):
            return [(self.path / JOB, "the job record is malformed")]
        problems = []
        for rel, digest in sorted(used.items()):
            folder = inside(self.root, rel)
            marker = folder / JOB
            try:
                other = read_json(marker, "job record") if marker.is_file() else None
            except ArtifactError as exc:
                problems.append((marker, str(exc).split(": ", 1)[-1]))
                continue
            if not isinstance(other, dict) or other.get("status") != "done":
                problems.append((marker, f"is not the finished job {self.what} used"))
            elif not _well_formed(other):
                problems.append((marker, "the job record is malformed"))
            elif other.get("result") != digest:
                problems.append((marker, f"holds another result than the one {self.what} used"))
            else:
                problems += self._verify(folder, other)
        return problems

    def _used_jobs(self) -> dict[str, str]:
        """The result digest of every finished job in :attr:`uses`, by its folder."""
        used = {}
        for rel in self.uses:
            base = inside(self.root, rel)
            for marker in sorted(base.rglob(JOB)) if base.is_dir() else []:
                record = read_json(marker, "job record")
                if isinstance(record, dict) and record.get("status") == "done":
                    used[relative_to_root(self.root, marker.parent)] = str(record.get("result"))
        return used

    def repair(self, found: Inspection, log: Log = notice) -> None:
        """Move the files that failed verification aside (``NAME.corrupt``), and say so."""
        if not found.problems:
            return
        for path, problem in found.problems:
            log(f"{path}: {problem}; rerunning {self.what} from its last verified checkpoint")
            if path.is_file():
                with storage_errors(path, "move aside"):
                    replace(path, path.with_name(path.name + QUARANTINE_SUFFIX))
        result = self.path / RESULT
        if result.is_file():  # never reuse a result whose job is being rerun
            with storage_errors(result, "move aside"):
                replace(result, result.with_name(result.name + QUARANTINE_SUFFIX))
        self.claim(force=True)

    # -- writing -------------------------------------------------------------------------------

    def claim(self, force: bool = False) -> None:
        """Record this job's key in the folder (keeps a matching record that is already there)."""
        marker = self.path / JOB
        if marker.is_file() and not force:
            return
        write_json(
            marker,
            {"format": JOB_FORMAT, "key": self.key, "what": self.what, "status": "started"},
        )

    def finish(self, result: dict[str, Any]) -> dict[str, Any]:
        """Write ``result.json`` and record the digests that make the job reusable."""
        folder = self.path
        digest = write_json(folder / RESULT, result)
        write_json(
            folder / JOB,
            {
                "format": JOB_FORMAT,
                "key": self.key,
                "what": self.what,
                "status": "done",
                "robustrl": __version__,
                "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                "host": socket.gethostname(),
                **({"ray_node": RAY_NODE["id"]} if RAY_NODE["id"] else {}),
                "result": digest,
                "artifacts": artifact_digests(folder),
                **({"used": self._used_jobs()} if self.uses else {}),
            },
        )
        return result


def artifact_digests(folder: Path) -> dict[str, str]:
    """sha256 of every file a job left in ``folder`` (recursively), but volatile ones."""
    digests = {}
    for base, dirs, files in os.walk(folder, followlinks=False):
        dirs.sort()
        for name in sorted(files):
            path = Path(base) / name
            if (
                name in VOLATILE
                or name.startswith(EVENTS_PREFIX)  # TensorBoard's view of metrics.jsonl
                or name.endswith((TMP_SUFFIX, QUARANTINE_SUFFIX))
                or path.is_symlink()
            ):
                continue
            digests[path.relative_to(folder).as_posix()] = sha256_file(path)
    return digests


def fitting(found: Inspection, folder: JobFolder, model: type[BaseModel] | None) -> Inspection:
    """``found``, unless it is a finished job whose result does not fit ``model`` (files that
    verify, but a result edited with its digest, or written by another robustrl): then the
    job counts as damaged, and is repaired and run again like one that fails its digests."""
    if model is None or found.state != "done":
        return found
    try:
        model.model_validate(found.result)
    except ValidationError as exc:
        first = exc.errors(include_url=False)[0]
        where = ".".join(str(part) for part in first["loc"]) or "(top level)"
        why = f"does not fit a job result ({where}: {first['msg']})"
        return Inspection("started", problems=[(folder.path / RESULT, why)])
    return found


def run_job(
    folder: JobFolder,
    compute: Callable[[], dict[str, Any]],
    log: Log = notice,
    model: type[BaseModel] | None = None,
) -> dict[str, Any]:
    """The job's verified result from disk, or ``compute()``'s after (re)running it.

    ``compute`` writes its artifacts into ``folder.path`` and returns the JSON-ready result;
    with ``model``, a result on disk that does not fit it is rerun (:func:`fitting`).
    """
    found = fitting(folder.inspect(), folder, model)
    if found.state == "done":
        assert found.result is not None
        return found.result
    folder.repair(found, log)
    folder.claim()
    return folder.finish(compute())
