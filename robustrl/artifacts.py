"""Artifacts on disk: atomic JSON writes, content keys, and folders claimed by one job.

Every job of an audit (an adversary seed, a hardened victim, an evaluation) is a pure function
of its inputs. Its folder is *claimed* with the content hash of those inputs, so a rerun finds
its finished result and skips it, a killed run resumes into the right folder, and a folder that
holds a job of other settings is never silently reused.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

from robustrl.errors import RobustRLError

JOB = "job.json"
RESULT = "result.json"


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as JSON to ``path`` atomically (temporary name, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def content_key(payload: Any) -> str:
    """sha256 of the canonical JSON of ``payload``."""
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def file_digest(path: Path) -> str:
    """sha256 of a file's bytes (adversaries are keyed by their weights, not their path)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def claim(folder: Path, key: str, what: str = "a job") -> None:
    """Mark ``folder`` as the home of job ``key``; refuse one that holds a different job.

    Without this, resuming into a folder trained with other settings would silently mix
    checkpoints or reuse stale results.
    """
    folder.mkdir(parents=True, exist_ok=True)
    marker = folder / JOB
    if marker.is_file():
        found = json.loads(marker.read_text()).get("key")
        if found != key:
            raise RobustRLError(
                f"{folder}: holds {what} run with other settings (job {str(found)[:12]}, "
                f"now {key[:12]}); choose another --out or pass --force"
            )
        return
    write_json(marker, {"key": key})


def finished(folder: Path) -> dict[str, Any] | None:
    """The job's result if it finished (``result.json`` exists), else None."""
    path = folder / RESULT
    return json.loads(path.read_text()) if path.is_file() else None
