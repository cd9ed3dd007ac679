"""Numbers read from files and specs: finite floats, and how a bad one is shown in a message.

JSON and YAML read integers of any length, and ``float()`` of one beyond the float range raises
OverflowError (not ValueError), so every reader that takes a number from a file or a spec goes
through :func:`finite_float`, and messages show a value through :func:`shown`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: Longest repr of a bad value that a message shows.
SHOWN_CHARS = 60


def finite_float(value: Any) -> float | None:
    """``value`` as a finite float; None for a bool, a non-number, NaN, an infinity, or an
    integer too large for a float."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.integer, np.floating)
    ):
        return None
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


def shown(value: Any) -> str:
    """``repr(value)``, cut to :data:`SHOWN_CHARS` characters (a message names the value, not
    a 400-digit integer)."""
    text = repr(value)
    return text if len(text) <= SHOWN_CHARS else f"{text[: SHOWN_CHARS - 3]}..."
