"""The best board-reading response to a tic-tac-toe mixture policy, by policy improvement.

A mixture policy (what the PSRO defense ships) plays one of its members a whole game. Its exact
best response (:func:`~robustrl.evaluation.exact.tictactoe_mixture_best_response`) infers the
member from the victim's moves, so its move depends on the game's history, not only on the
board; an adversary network that reads the board cannot play it. This module finds the best
response such a network *can* play: a policy from boards to moves (board-Markov).

Against member k alone every board-Markov policy π is scored by an ordinary expectimax; against
the mixture its win probability is the weighted sum ``J(π) = Σ_k w_k J_k(π)``. Finding the best
π is a search over memoryless policies (hard in general), so this finds a local optimum by
*policy improvement*: with ``R_k(s)`` the probability of reaching board s against member k under
the current π, one sweep from the last boards to the first sets

    π'(s) = argmax_a Σ_k w_k R_k(s) Q_k(s, a; π')

where ``Q_k(s, a; π')`` plays π' below s (already swept). By the performance-difference
identity ``J(π') - J(π) = Σ_k w_k Σ_s R_k(s) [Q_k(s, π'(s); π') - Q_k(s, π(s); π')]``, every
term of which the sweep makes non-negative, no sweep lowers the win probability; sweeps run
until the policy stands still (or ``max_sweeps``). The start is the best of a few candidates
(each member's own best response and the best response to the members' average move), so the
result is never worse than any of them. Its value is exact; its optimality among board-Markov
policies is not claimed: it is a lower bound on what a board-reading adversary can reach, the
belief-state best response an upper bound.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from robustrl.evaluation.exact import (
    Cells,
    ExactValue,
    MoveProbs,
    _better,
    _normalized,
    _place,
    _terminal,
    mixture_prior,
    piece,
    tictactoe_best_response,
    tictactoe_reach,
    tictactoe_value,
    to_move,
)

#: Improvement sweeps at most (a tic-tac-toe mixture settles in a handful).
MAX_SWEEPS = 50


@dataclass
class _Tree:
    """The boards that matter against the mixture, deepest first, and the members' moves."""

    #: Non-terminal boards reachable with any adversary play against a member with weight > 0,
    #: ordered by the number of pieces, most first (children before parents).
    boards: list[Cells]
    #: The adversary's legal moves at each of its boards.
    adversary: dict[Cells, list[int]]
    #: Each member's normalized move probabilities at each victim board (K x 9).
    victim: dict[Cells, np.ndarray]


def _tree(members: Sequence[MoveProbs], prior: np.ndarray, adversary_seat: int) -> _Tree:
    mine, theirs = piece(adversary_seat), piece(1 - adversary_seat)
    adversary: dict[Cells, list[int]] = {}
    victim: dict[Cells, np.ndarray] = {}
    frontier: set[Cells] = {(0,) * 9}
    layers: list[list[Cells]] = []
    while frontier:
        layer = sorted(frontier)
        layers.append(layer)
        following: set[Cells] = set()
        for cells in layer:
            empty = [i for i, c in enumerate(cells) if c == 0]
            if to_move(cells) == adversary_seat:
                adversary[cells] = empty
                children = [_place(cells, i, mine) for i in empty]
            else:
                table = np.zeros((len(members), 9))
                for k, member in enumerate(members):
                    if prior[k] > 0:
                        table[k] = _normalized(member(cells), f"member {k}'s", cells)
                victim[cells] = table
                played = (table * prior[:, None]).sum(axis=0)
                children = [_place(cells, i, theirs) for i in empty if played[i] > 0]
            following.update(c for c in children if _terminal(c, mine) is None)
        frontier = following
    boards = [cells for layer in reversed(layers) for cells in layer]
    return _Tree(boards, adversary, victim)


class MarkovSolver:
    """Board-Markov policies scored and improved against one mixture (module docstring)."""

    def __init__(
        self, members: Sequence[MoveProbs], weights: Sequence[float], adversary_seat: int
    ) -> None:
        self.prior = mixture_prior(members, weights, adversary_seat)
        self.members = list(members)
        self._mine, self._theirs = piece(adversary_seat), piece(1 - adversary_seat)
        self.tree = _tree(self.members, self.prior, adversary_seat)

    @property
    def victim_nodes(self) -> int:
        """The victim boards the tree holds."""
        return len(self.tree.victim)

    def _child(
        self, cells: Cells, move: int, mark: int, values: dict[Cells, np.ndarray]
    ) -> np.ndarray:
        child = _place(cells, move, mark)
        ended = _terminal(child, self._mine)
        if ended is not None:
            return np.broadcast_to(np.asarray(ended), (len(self.members), 3))
        return values[child]

    def _victim_value(self, cells: Cells, values: dict[Cells, np.ndarray]) -> np.ndarray:
        """Each member's (win, tie, loss) at a victim board: a move onto an occupied cell
        loses for the victim (PettingZoo's rule); rows of members with weight 0 stay 0."""
        table = self.tree.victim[cells]
        out = np.zeros((len(self.members), 3))
        for i, c in enumerate(cells):
            column = table[:, i]
            if not column.any():
                continue
            if c != 0:
                out[:, 0] += column
            else:
                out += column[:, None] * self._child(cells, i, self._theirs, values)
        return out

    def values(self, policy: dict[Cells, int]) -> dict[Cells, np.ndarray]:
        """Each member's (win, tie, loss) from every board under ``policy`` (K x 3)."""
        values: dict[Cells, np.ndarray] = {}
        for cells in self.tree.boards:
            if cells in self.tree.adversary:
                values[cells] = self._child(cells, policy[cells], self._mine, values)
            else:
                values[cells] = self._victim_value(cells, values)
        return values

    def reach(self, policy: dict[Cells, int]) -> dict[Cells, np.ndarray]:
        """The probability of reaching each board against each member under ``policy``."""
        reach: dict[Cells, np.ndarray] = {(0,) * 9: np.ones(len(self.members))}
        for cells in reversed(self.tree.boards):  # parents before children
            here = reach.get(cells)
            if here is None or not here.any():
                continue
            if cells in self.tree.adversary:
                moves = [(policy[cells], self._mine, here)]
            else:
                table = self.tree.victim[cells]
                moves = [
                    (i, self._theirs, here * table[:, i])
                    for i, c in enumerate(cells)
                    if c == 0 and table[:, i].any()
                ]
            for move, mark, p in moves:
                child = _place(cells, move, mark)
                if _terminal(child, self._mine) is None:
                    reach[child] = reach.get(child, 0.0) + p
        return reach

    def score(self, policy: dict[Cells, int]) -> tuple[float, float, float]:
        """``policy``'s (win, tie, loss) against the mixture."""
        return _triple(self.prior @ self.values(policy)[(0,) * 9])

    def improve(self, policy: dict[Cells, int]) -> dict[Cells, int]:
        """One sweep of policy improvement from the last boards to the first (module
        docstring); a board's move changes only for a strictly better one."""
        reach = self.reach(policy)
        new: dict[Cells, int] = {}
        values: dict[Cells, np.ndarray] = {}
        for cells in self.tree.boards:
            if cells not in self.tree.adversary:
                values[cells] = self._victim_value(cells, values)
                continue
            weight = self.prior * reach.get(cells, np.zeros(len(self.members)))
            best_move = policy[cells]
            best_q = self._child(cells, best_move, self._mine, values)
            if weight.any():
                best = _triple(weight @ best_q)
                for move in self.tree.adversary[cells]:
                    q = self._child(cells, move, self._mine, values)
                    candidate = _triple(weight @ q)
                    if _better(candidate, best):
                        best, best_move, best_q = candidate, move, q
            new[cells] = best_move
            values[cells] = best_q
        return new

    def complete(self, moves: dict[Cells, int]) -> dict[Cells, int]:
        """A policy on every adversary board: ``moves`` where it has one, else the first
        empty cell (boards ``moves`` never reaches)."""
        return {b: moves.get(b, empty[0]) for b, empty in self.tree.adversary.items()}


def _triple(v: np.ndarray) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


def tictactoe_markov_best_response(
    members: Sequence[MoveProbs],
    weights: Sequence[float],
    adversary_seat: int,
    max_sweeps: int = MAX_SWEEPS,
) -> ExactValue:
    """A board-Markov best response to the mixture that plays member k a whole game with
    probability ``weights[k]``, by policy improvement from the best of each member's best
    response and the best response to the members' average move (module docstring). Its
    ``win``/``tie``/``loss`` are its exact values against the mixture, its ``policy`` a move
    at every adversary board of the mixture's tree. With one member it is
    :func:`~robustrl.evaluation.exact.tictactoe_best_response`'s value."""
    solver = MarkovSolver(members, weights, adversary_seat)
    prior = solver.prior

    def average(cells: Cells) -> np.ndarray:
        return prior @ solver.tree.victim[cells]

    starts = [tictactoe_best_response(average, adversary_seat).policy]
    starts += [
        tictactoe_best_response(m, adversary_seat).policy
        for m, w in zip(solver.members, prior, strict=True)
        if w > 0
    ]
    scored = [(solver.score(p), p) for p in map(solver.complete, starts)]
    best_score, policy = scored[0]
    for score, candidate in scored[1:]:
        if _better(score, best_score):
            best_score, policy = score, candidate
    for _ in range(max_sweeps):
        new = solver.improve(policy)
        if new == policy:
            break
        score = solver.score(new)
        if not _better(score, best_score):
            break
        best_score, policy = score, new
    win, tie, loss = best_score
    return ExactValue(adversary_seat, win, tie, loss, solver.victim_nodes, policy)


def tictactoe_mixture_value(
    adversary: MoveProbs,
    members: Sequence[MoveProbs],
    weights: Sequence[float],
    adversary_seat: int,
) -> tuple[float, float, float]:
    """The exact (win, tie, loss) of an adversary that plays known move distributions at its
    boards against the mixture: the weighted sum of its values against the members."""
    total = np.zeros(3)
    prior = mixture_prior(members, weights, adversary_seat)
    for member, weight in zip(members, prior, strict=True):
        if weight > 0:
            total += weight * np.asarray(tictactoe_value(adversary, member, adversary_seat))
    return _triple(total)


def tictactoe_mixture_reach(
    policy: dict[Cells, int],
    members: Sequence[MoveProbs],
    weights: Sequence[float],
    adversary_seat: int,
) -> dict[Cells, float]:
    """The adversary's boards that ``policy`` reaches against the mixture, with their
    probabilities (the members' reach, weighted)."""
    reach: dict[Cells, float] = {}
    prior = mixture_prior(members, weights, adversary_seat)
    for member, weight in zip(members, prior, strict=True):
        if weight <= 0:
            continue
        for cells, p in tictactoe_reach(policy, member, adversary_seat).items():
            reach[cells] = reach.get(cells, 0.0) + weight * p
    return reach
