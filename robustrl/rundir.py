"""Run directories: never overwritten by accident, resumable on request."""

from __future__ import annotations

import shutil
from pathlib import Path

from robustrl.errors import RobustRLError


def prepare_run_dir(path: str | Path, resume: bool = False, force: bool = False) -> Path:
    """Create ``path`` for a new run, or reuse it.

    An existing non-empty directory is kept and continued with ``resume``, wiped with
    ``force``, and otherwise refused with a message that names both options.
    """
    path = Path(path)
    if resume and force:
        raise RobustRLError("--resume and --force exclude each other")
    if path.exists() and not path.is_dir():
        raise RobustRLError(f"{path}: exists and is not a directory")
    if path.is_dir() and any(path.iterdir()):
        if force:
            shutil.rmtree(path)
        elif not resume:
            raise RobustRLError(
                f"{path}: the run directory already holds a run; pass --resume to continue it "
                "or --force to replace it"
            )
    path.mkdir(parents=True, exist_ok=True)
    return path
