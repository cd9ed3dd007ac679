"""Checks of the keyword arguments that games take from spec files (``game.kwargs``).

A spec's ``kwargs`` are free-form, so each game checks its own: the type (a bool is not a
number), finiteness, and a range that keeps memory and time bounded. Every failure is a
:class:`~robustrl.errors.GameError` naming the game and the argument.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from robustrl.errors import GameError
from robustrl.numbers import finite_float, shown

#: Longest episode a game may be configured for (an evaluation plays whole episodes).
MAX_EPISODE_STEPS = 100_000


def integer(game: str, name: str, value: Any, low: int, high: int) -> int:
    """``value`` as an int in ``[low, high]``; GameError otherwise."""
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, np.integer))
        or not (low <= value <= high)
    ):
        raise GameError(
            f"{game}: {name} must be an integer in [{low:,}, {high:,}], got {shown(value)}"
        )
    return int(value)


def number(game: str, name: str, value: Any, low: float, high: float) -> float:
    """``value`` as a finite float in ``[low, high]``; GameError otherwise."""
    number = finite_float(value)
    if number is None or not low <= number <= high:
        raise GameError(
            f"{game}: {name} must be a number in [{low:g}, {high:g}], got {shown(value)}"
        )
    return number
