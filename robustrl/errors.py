"""The errors robustrl raises for bad input.

Every error a user can cause derives from :class:`RobustRLError`. The CLI turns each into one
message on stderr and exit code 2 (``exit_code``), with no traceback; anything else is a bug and
exits 1. Library users catch :class:`RobustRLError` (or a subclass) in the same way.
"""

from __future__ import annotations

from pathlib import Path


class RobustRLError(Exception):
    """Base of every error caused by the user's input; the message says what to fix."""

    exit_code: int = 2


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


class GameError(RobustRLError):
    """A game that does not exist, or actions that do not fit it (shape, dtype, NaN)."""


class NotAvailableError(RobustRLError):
    """A command or feature whose machinery is not part of this version yet."""
