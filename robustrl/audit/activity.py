"""What this process is working on, for the message an interrupted run prints."""

from __future__ import annotations

from collections.abc import Sequence

_stage: str | None = None
_running: list[str] = []


def set_stage(name: str | None) -> None:
    """The stage now running (None between stages)."""
    global _stage
    _stage = name


def set_running(labels: Sequence[str]) -> None:
    """The jobs now running."""
    _running[:] = list(labels)


def describe() -> str:
    """``during stage attacks (running: attack baseline seed 0, ...)``, or '' when idle."""
    text = f"during stage {_stage}" if _stage else ""
    if _running:
        shown = ", ".join(_running[:4]) + (
            f" and {len(_running) - 4} more" if len(_running) > 4 else ""
        )
        text += f" (running: {shown})"
    return text.strip()
