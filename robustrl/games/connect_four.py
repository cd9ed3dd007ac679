"""Connect four on a bitboard: the primitives the search players and the searched best
response share.

The usual 7x6 bitboard with a sentinel row: bit ``col * 7 + row``, row 0 at the bottom, so a
shift by 1, 7, 6 or 8 walks a vertical, horizontal or diagonal line and the empty sentinel row
stops wrap-around. PettingZoo's boards are a flat list of cells, index ``row * 7 + col`` with
row 0 at the top, 0 empty, 1 the first player's (seat 0), 2 the second's.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: PettingZoo's connect four, by its import path.
CONNECT_FOUR = "pettingzoo.classic.connect_four_v3:env"

W, H = 7, 6
COL = H + 1  # bits per column: six cells and the sentinel
ORDER = (3, 2, 4, 1, 5, 0, 6)  # centre first: alpha-beta prunes more
BOTTOM = [1 << (c * COL) for c in range(W)]
TOP = [1 << (c * COL + H - 1) for c in range(W)]
FULL = sum(((1 << H) - 1) << (c * COL) for c in range(W))


def _windows() -> list[int]:
    """The 69 lines of four cells as bitboard masks."""
    out = []
    for c in range(W):
        for r in range(H):
            for dc, dr in ((1, 0), (0, 1), (1, 1), (1, -1)):
                cells = [(c + k * dc, r + k * dr) for k in range(4)]
                if all(0 <= x < W and 0 <= y < H for x, y in cells):
                    out.append(sum(1 << (x * COL + y) for x, y in cells))
    return out


WINDOWS = _windows()


def bitboard(cells: Sequence[int], mark: int) -> int:
    """The bitboard of ``mark``'s pieces from PettingZoo's cells."""
    bits = 0
    for r in range(H):
        for c in range(W):
            if cells[r * W + c] == mark:
                bits |= 1 << (c * COL + (H - 1 - r))
    return bits


def plane_bits(plane: np.ndarray) -> int:
    """The bitboard of one observation plane (42 cells in PettingZoo's order, set where > 0.5)."""
    return bitboard((np.asarray(plane).reshape(-1) > 0.5).tolist(), True)


def cells_of(first: int, second: int) -> tuple[int, ...]:
    """PettingZoo's cells of a position: ``first`` seat 0's bitboard, ``second`` seat 1's."""
    out = [0] * (W * H)
    for r in range(H):
        for c in range(W):
            bit = 1 << (c * COL + (H - 1 - r))
            out[r * W + c] = 1 if first & bit else 2 if second & bit else 0
    return tuple(out)


def four(bits: int) -> bool:
    """True when ``bits`` holds four in a row (the sentinel row stops wrap-around)."""
    for shift in (1, COL, COL - 1, COL + 1):
        m = bits & (bits >> shift)
        if m & (m >> (2 * shift)):
            return True
    return False


def legal(mask: int, col: int) -> bool:
    """True when column ``col`` has room in the position whose pieces are ``mask``."""
    return not mask & TOP[col]


def stone(mask: int, col: int) -> int:
    """The bit a piece dropped in ``col`` lands on."""
    return ((mask + BOTTOM[col]) | mask) ^ mask


def heuristic(mine: int, theirs: int) -> float:
    """A leaf's score in (-0.5, 0.5): open windows of three and two, mine minus theirs.

    Antisymmetric (``heuristic(a, b) == -heuristic(b, a)``), as negamax needs."""
    score = 0.0
    for w in WINDOWS:
        a, b = mine & w, theirs & w
        if a and not b:
            n = a.bit_count()
            score += 0.02 if n == 3 else 0.004 if n == 2 else 0.0
        elif b and not a:
            n = b.bit_count()
            score -= 0.02 if n == 3 else 0.004 if n == 2 else 0.0
    return max(-0.49, min(0.49, score))


def negamax(mine: int, theirs: int, depth: int, alpha: float, beta: float) -> float:
    """The value of a position for the side to move (``mine``), searched ``depth`` plies by
    alpha-beta: a win found with ``d`` plies left scores ``1 + 0.01 * d`` (sooner is better),
    a full board 0, a leaf :func:`heuristic`."""
    mask = mine | theirs
    if mask == FULL:
        return 0.0
    if depth == 0:
        return heuristic(mine, theirs)
    moves = [c for c in ORDER if legal(mask, c)]
    for col in moves:
        if four(mine | stone(mask, col)):
            return 1.0 + 0.01 * depth
    best = -np.inf
    for col in moves:
        value = -negamax(theirs, mine | stone(mask, col), depth - 1, -beta, -alpha)
        if value > best:
            best = value
        if best > alpha:
            alpha = best
        if alpha >= beta:
            break
    return float(best)


def move_values(mine: int, theirs: int, depth: int) -> dict[int, float]:
    """Each legal column's value for the side to move (``mine``) by a ``depth``-ply minimax: a
    win now ``1 + 0.01 * depth``, else the negated :func:`negamax` of the reply. Each move is
    searched with a full window, so its value is exact and ties tell."""
    mask = mine | theirs
    values: dict[int, float] = {}
    for col in ORDER:
        if not legal(mask, col):
            continue
        after = mine | stone(mask, col)
        if four(after):
            values[col] = 1.0 + 0.01 * depth
        else:
            values[col] = -negamax(theirs, after, depth - 1, -np.inf, np.inf)
    return values
