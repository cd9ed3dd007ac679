"""The errors robustrl raises for bad input and for conditions the user must fix.

Every error a user can cause derives from :class:`RobustRLError`. The CLI turns each into one
message on stderr and exit code 2 (``exit_code``), with no traceback; anything else is a bug and
exits 1. Library users catch :class:`RobustRLError` (or a subclass) in the same way.

Errors raised inside worker processes (local pool or Ray) travel back to the main process by
pickle; :meth:`RobustRLError.__reduce__` keeps every attribute on the way.
"""

from __future__ import annotations

import errno as _errno
import os
from pathlib import Path
from typing import Any


def _rebuild(cls: type[RobustRLError], args: tuple[Any, ...], state: dict[str, Any]) -> Any:
    error = cls.__new__(cls)
    Exception.__init__(error, *args)
    error.__dict__.update(state)
    return error


class RobustRLError(Exception):
    """Base of every error caused by the user's input; the message says what to fix."""

    exit_code: int = 2

    def __reduce__(self) -> tuple[Any, ...]:
        # Subclasses have their own __init__ signatures; rebuild without calling them.
        return (_rebuild, (type(self), self.args, dict(self.__dict__)))


class SpecError(RobustRLError):
    """A spec file or value that cannot be read or does not validate.

    ``problems`` holds one line per problem, each naming the field path (``attacks[1].norm``) and,
    where known, the file, line and column.
    """

    def __init__(self, problems: list[str] | str, *, file: str | Path | None = None) -> None:
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        self.file = str(file) if file is not None else None
        super().__init__("\n".join(self.problems))


class InputFileError(RobustRLError):
    """A file that is missing, unreadable, or not what its name promises."""


class PolicyLoadError(RobustRLError):
    """A policy that cannot be loaded, is untrusted, or does not fit its game."""


class PolicyRuntimeError(RobustRLError):
    """A policy that raised, exited, or returned actions that do not fit while it played.

    The message names the policy reference, the seat and what the policy returned.
    """


class GameError(RobustRLError):
    """A game that does not exist, or actions that do not fit it (shape, dtype, NaN)."""


class RunDirError(RobustRLError):
    """A run directory robustrl may not use: not a run, used by another process, or unsafe."""


class ArtifactError(RobustRLError):
    """An artifact of a run that fails verification and that robustrl cannot recompute."""


#: errno values that mean "the storage refused": the user frees space or fixes permissions.
STORAGE_ERRNOS = frozenset(
    {
        _errno.ENOSPC,
        _errno.EDQUOT,
        _errno.EROFS,
        _errno.EACCES,
        _errno.EPERM,
        _errno.EFBIG,
        _errno.ENAMETOOLONG,
        _errno.ENOTDIR,
        _errno.ENOENT,
        _errno.EEXIST,
        _errno.EISDIR,
        _errno.EIO,
    }
)

_ADVICE = {
    _errno.ENOSPC: "free space on that filesystem",
    _errno.EDQUOT: "free space within your disk quota",
    _errno.EFBIG: "raise the file-size limit (ulimit -f) or free space",
    _errno.EROFS: "choose a run directory on a writable filesystem (--out)",
    _errno.EACCES: "fix the permissions or choose another run directory (--out)",
    _errno.EPERM: "fix the permissions or choose another run directory (--out)",
    _errno.EIO: "check the disk",
}


class StorageError(RobustRLError):
    """A file robustrl cannot write or read: a full disk, a read-only filesystem, permissions.

    The message names the path, the reason and what to do; everything written before stays
    intact (files are written under a temporary name and renamed), so ``--resume`` continues.
    """

    def __init__(self, path: str | Path, error: OSError, action: str = "write") -> None:
        self.path = str(path)
        self.errno = error.errno
        reason = error.strerror or str(error)
        advice = _ADVICE.get(error.errno or 0, "fix the cause")
        message = f"cannot {action} {self.path}: {reason}; {advice}"
        free = _free_space(Path(self.path))
        if error.errno in (_errno.ENOSPC, _errno.EDQUOT, _errno.EFBIG) and free is not None:
            message += f" ({free / 2**20:,.0f} MiB free there now)"
        message += ", then rerun with --resume: finished work is kept"
        super().__init__(message)


def _free_space(path: Path) -> int | None:
    for candidate in (path, *path.parents):
        try:
            stat = os.statvfs(candidate)
        except OSError:
            continue
        return stat.f_bavail * stat.f_frsize
    return None
