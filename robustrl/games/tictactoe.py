"""Tic-tac-toe on 9-bit boards: the minimax the scripted search player plays.

Bit ``i`` is cell ``i`` in PettingZoo's order (the action that marks it). The eight lines are
closed under transposition, so they are the same set whether the cells run by row or by column.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

#: PettingZoo's tic-tac-toe, by its import path.
TIC_TAC_TOE = "pettingzoo.classic.tictactoe_v3:env"

LINES = ((0, 1, 2), (3, 4, 5), (6, 7, 8), (0, 3, 6), (1, 4, 7), (2, 5, 8), (0, 4, 8), (2, 4, 6))
_MASKS = tuple(sum(1 << i for i in line) for line in LINES)
FULL = (1 << 9) - 1


def plane_bits(plane: np.ndarray) -> int:
    """The 9-bit board of one observation plane (set where > 0.5)."""
    bits = 0
    for index in np.flatnonzero(np.asarray(plane).reshape(-1) > 0.5):
        bits |= 1 << int(index)
    return bits


def won(bits: int) -> bool:
    """True when ``bits`` holds a line."""
    return any(bits & m == m for m in _MASKS)


@lru_cache(maxsize=65_536)
def negamax(mine: int, theirs: int, depth: int) -> float:
    """The value of a position for the side to move: a win found with ``d`` plies left scores
    ``1 + 0.01 * d`` (sooner is better), a loss the negation, a full board or a leaf 0. The
    whole game has under 6,000 positions, so the cache holds every one a search meets."""
    mask = mine | theirs
    if mask == FULL or depth == 0:
        return 0.0
    moves = [i for i in range(9) if not mask >> i & 1]
    for i in moves:
        if won(mine | 1 << i):
            return 1.0 + 0.01 * depth
    return max(-negamax(theirs, mine | 1 << i, depth - 1) for i in moves)


def move_values(mine: int, theirs: int, depth: int) -> dict[int, float]:
    """Each free cell's value for the side to move by a ``depth``-ply minimax (9: perfect)."""
    mask = mine | theirs
    values: dict[int, float] = {}
    for i in range(9):
        if mask >> i & 1:
            continue
        after = mine | 1 << i
        values[i] = 1.0 + 0.01 * depth if won(after) else -negamax(theirs, after, depth - 1)
    return values
