"""Exact worst cases of the small board games: the limit every attack number is read against.

An RL attack's win rate says how well *that* adversary learned; the best response says how much
the victim can be beaten at all. Two PettingZoo classics are small enough to compute it:

* **Tic-tac-toe** (``pettingzoo.classic.tictactoe_v3:env``): the exact best-response value
  against any stochastic victim by full expectimax over the game tree
  (:func:`tictactoe_best_response`): at every victim node the victim's move distribution, read
  from its policy; at every adversary node the move that maximizes the win probability (ties
  broken toward the larger tie probability); memoized on the board. Either seat.
* **Connect four** (``pettingzoo.classic.connect_four_v3:env``): a best response by
  depth-limited search (:class:`ConnectFourSearch`), on the usual 7x6 bitboard with a sentinel
  row: the adversary maximizes, the victim's nodes take the expectation over its moves (its
  argmax when deterministic), immediate wins end a line, and a count of open windows scores
  the leaves. :func:`play_connect_four` reports its win rate over N games with a Wilson
  interval.

The victim's move distribution at a board comes from its policy through the observation it
would get in play: the board is set on a scratch copy of the PettingZoo environment, the
environment's own ``observe()`` gives the raw observation, and the turn-based adapter writes
it (:meth:`~robustrl.games.pettingzoo_turns.PettingZooTurnGame.encode`), so no layout logic
is repeated here. Boards are PettingZoo's: a flat list of cells, 0 empty, 1 the first player's
(seat 0), 2 the second's; tic-tac-toe's moves are cell indices, connect four's columns.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces

from robustrl.errors import GameError, RobustRLError
from robustrl.evaluation.stats import wilson_interval
from robustrl.games import make
from robustrl.games.base import TIE, WIN_0, WIN_1, action_mask_slice
from robustrl.games.connect_four import (
    CONNECT_FOUR,
    FULL,
    ORDER,
    W,
    bitboard,
    cells_of,
    four,
    heuristic,
    legal,
    stone,
)
from robustrl.games.pettingzoo_turns import PettingZooTurnGame
from robustrl.games.scripted import RandomPlayer
from robustrl.games.tictactoe import LINES, TIC_TAC_TOE
from robustrl.policies.actor import ScriptedActor, episodes_ended, forget
from robustrl.policies.guard import GuardedActor
from robustrl.policies.io import LoadedPolicy, load_policy
from robustrl.policies.mixture import read_mixture
from robustrl.specs import GameSpec, PolicyRef

#: The games this module solves, by their import path.
GAMES = (TIC_TAC_TOE, CONNECT_FOUR)

#: A board: PettingZoo's flat cells (0 empty, 1 seat 0's mark, 2 seat 1's).
Cells = tuple[int, ...]
#: A victim's move distribution at a board where it is to move (one entry per action).
MoveProbs = Callable[[Cells], np.ndarray]

_EPS = 1e-12


def piece(seat: int) -> int:
    """The mark of ``seat`` on a PettingZoo board (1 for seat 0, 2 for seat 1)."""
    return seat + 1


def to_move(cells: Cells) -> int:
    """The seat to move on a board of either game (seat 0 moves when the counts are equal)."""
    return 0 if cells.count(1) == cells.count(2) else 1


# -- the victim's moves at a board ---------------------------------------------------------------


class BoardObserver:
    """A board as one seat's robustrl observation, exactly as in play.

    The board is set on a scratch copy of the environment, whose own ``observe()`` gives the
    raw observation (planes and legal-move mask), which the turn-based adapter encodes.
    """

    def __init__(self, game: PettingZooTurnGame) -> None:
        if game.id not in GAMES:
            raise GameError(f"exact best responses know {', '.join(GAMES)}, not {game.id!r}")
        self.game = game
        self._env = game.scratch_env()
        self._core: Any = getattr(self._env, "unwrapped", self._env)

    def observe(self, cells: Cells, seat: int) -> np.ndarray:
        """``seat``'s flat observation of ``cells`` with ``seat`` to move."""
        core = self._core
        if self.game.id == TIC_TAC_TOE:
            core.board.squares = list(cells)
        else:
            core.board = list(cells)
        agent = self.game.agents[seat]
        core.agent_selection = agent
        return self.game.encode(seat, core.observe(agent))

    def close(self) -> None:
        """Close the scratch environment."""
        self._env.close()


class PolicyMoves:
    """A victim policy's move distribution at a board, memoized on the board.

    A robustrl network gives its (masked) action probabilities, or a one-hot of its most
    likely move when ``deterministic``; the scripted ``random`` player is uniform over the legal
    moves; any other policy is queried for its deterministic move (a stochastic black box has
    no probabilities to read: RobustRLError).
    """

    def __init__(
        self, loaded: LoadedPolicy, observer: BoardObserver, seat: int, deterministic: bool
    ) -> None:
        self.observer, self.seat, self.deterministic = observer, seat, deterministic
        game = observer.game
        space = game.action_spaces[seat]
        assert isinstance(space, spaces.Discrete)  # every board game of GAMES moves discretely
        self.n = int(space.n)
        self._module = loaded.module
        actor = loaded.actor.actor if isinstance(loaded.actor, GuardedActor) else loaded.actor
        self._random = isinstance(actor, ScriptedActor) and isinstance(actor.player, RandomPlayer)
        self._mask = action_mask_slice(game.layouts[seat], game.action_spaces[seat])
        self._actor = loaded.actor
        if self._module is None and not self._random and not deterministic:
            raise RobustRLError(
                f"{loaded.ref}: the exact best response needs the victim's move probabilities; "
                "only robustrl networks (and the random player) give them: play it "
                "deterministically (without --stochastic) or give a robustrl network"
            )
        self._cache: dict[Cells, np.ndarray] = {}

    def __call__(self, cells: Cells) -> np.ndarray:
        """The victim's probabilities of each move at ``cells`` (the victim to move)."""
        hit = self._cache.get(cells)
        if hit is not None:
            return hit
        obs = self.observer.observe(cells, self.seat)
        probs = np.zeros(self.n)
        if self._random:
            assert self._mask is not None
            legal = obs[self._mask] > 0.5
            probs[legal] = 1.0 / max(int(legal.sum()), 1)
        elif self._module is not None:
            with torch.inference_mode():
                x = torch.as_tensor(obs[None])
                if self.deterministic:
                    probs[int(self._module.mean_action(x)[0])] = 1.0
                else:
                    dist = self._module.distribution(x)
                    probs = dist.probs[0].double().numpy().copy()  # type: ignore[union-attr]
        else:
            probs[int(np.asarray(self._actor.act(obs[None], deterministic=True))[0])] = 1.0
        self._cache[cells] = probs
        return probs


class MixtureMoves:
    """A mixture policy's move distribution as its opponent can know it during one game.

    The mixture plays one member a whole game, drawn with its weights; which one is hidden. The
    distribution at a board is the members' average under the belief, the posterior over the
    members given the victim's moves so far in this game (:meth:`observe`), which
    :meth:`new_game` resets to the weights. (Within one search the belief stands still: the
    search is depth-limited, and the belief moves with the game.)
    """

    def __init__(self, members: Sequence[PolicyMoves], weights: Sequence[float]) -> None:
        if not members or len(members) != len(weights):
            raise ValueError("a mixture needs one weight per member, and at least one member")
        self.members = list(members)
        #: The mixture's weights as its card gives them.
        self.weights = tuple(weights)
        self._prior = np.asarray(weights, dtype=np.float64) / float(np.sum(weights))
        self.belief = self._prior.copy()

    @property
    def observer(self) -> BoardObserver:
        """A board as the victim's observation (every member observes the same game)."""
        return self.members[0].observer

    def new_game(self) -> None:
        """A new game: a member drawn afresh, the belief back at the weights."""
        self.belief = self._prior.copy()

    def observe(self, cells: Cells, move: int) -> None:
        """The victim played ``move`` at ``cells``: Bayes' rule over the members. A move no
        member would make (probability 0 for all) leaves the belief as it was."""
        likelihood = np.array([float(m(cells)[move]) for m in self.members])
        posterior = self.belief * likelihood
        if posterior.sum() > 0:
            self.belief = posterior / posterior.sum()

    def __call__(self, cells: Cells) -> np.ndarray:
        """The belief-weighted probabilities of each move at ``cells``."""
        out = np.zeros(self.members[0].n)
        for b, member in zip(self.belief, self.members, strict=True):
            if b > 0:
                out += b * member(cells)
        return out


def victim_moves(
    game_spec: GameSpec | str, victim: PolicyRef | str, seat: int, deterministic: bool
) -> tuple[PolicyMoves, PettingZooTurnGame]:
    """The victim's :class:`PolicyMoves` for one of :data:`GAMES`, and the game it reads.

    A mixture policy has no move distribution of its own (it plays one member a whole game):
    tic-tac-toe solves it member by member (:func:`tictactoe_mixture_best_response`), connect
    four searches against its belief-weighted members (:class:`MixtureMoves`); here it is
    refused."""
    ref = victim if isinstance(victim, PolicyRef) else PolicyRef(ref=victim)
    if ref.kind == "mixture":
        raise RobustRLError(
            f"{ref.ref}: a mixture policy plays one member a whole game; its members' moves "
            "are read one by one (tictactoe_exact, play_connect_four)"
        )
    game = make(game_spec, num_envs=1, seed=0)
    if not isinstance(game, PettingZooTurnGame) or game.id not in GAMES:
        game.close()
        raise GameError(
            f"--game: exact best responses know {', '.join(GAMES)}, not {getattr(game, 'id', '')!r}"
        )
    loaded = load_policy(victim, game, seat, seed=0)
    return PolicyMoves(loaded, BoardObserver(game), seat, deterministic), game


@contextmanager
def victim_model(
    game_spec: GameSpec | str, victim: PolicyRef | str, seat: int, deterministic: bool
) -> Iterator[PolicyMoves | MixtureMoves]:
    """The victim's move model for one of :data:`GAMES`: its :class:`PolicyMoves`, or for a
    mixture policy its members' under a belief (:class:`MixtureMoves`); the scratch
    environments they read are closed on exit."""
    ref = victim if isinstance(victim, PolicyRef) else PolicyRef(ref=victim)
    card = read_mixture(Path(ref.ref)) if ref.kind == "mixture" else None
    made: list[tuple[PolicyMoves, PettingZooTurnGame]] = []
    try:
        for member in card.members if card is not None else [ref]:
            made.append(victim_moves(game_spec, member, seat, deterministic))
        moves = [m for m, _ in made]
        yield MixtureMoves(moves, card.weights) if card is not None else moves[0]
    finally:
        for moves_, game in made:
            moves_.observer.close()
            game.close()


# -- tic-tac-toe: expectimax over the whole tree -------------------------------------------------


def tictactoe_winner(cells: Cells) -> int:
    """The mark that holds a line (1 or 2), else 0."""
    for a, b, c in LINES:
        if cells[a] and cells[a] == cells[b] == cells[c]:
            return cells[a]
    return 0


@dataclass
class ExactValue:
    """The best response's outcome probabilities from the empty board (its seat's view)."""

    adversary_seat: int
    win: float
    tie: float
    loss: float
    #: Victim positions evaluated (distinct boards where the victim moves).
    victim_nodes: int
    #: The best response's move at each of its reachable boards.
    policy: dict[Cells, int] = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (without the policy)."""
        return {
            "adversary_seat": self.adversary_seat,
            "win": float(self.win),
            "tie": float(self.tie),
            "loss": float(self.loss),
            "victim_nodes": self.victim_nodes,
        }


def tictactoe_best_response(victim: MoveProbs, adversary_seat: int) -> ExactValue:
    """The exact best response to ``victim`` (which plays seat ``1 - adversary_seat``).

    Expectimax over the full tree: at the victim's boards the expectation over ``victim``'s
    distribution (probability on an occupied cell is an illegal move, which loses the game in
    PettingZoo), at the adversary's the move of the largest win probability, ties broken
    toward the larger tie probability. Returns the (win, tie, loss) probabilities of the
    adversary under its best response, from the empty board.
    """
    if adversary_seat not in (0, 1):
        raise ValueError(f"adversary_seat must be 0 or 1, got {adversary_seat}")
    memo: dict[Cells, tuple[float, float, float]] = {}
    policy: dict[Cells, int] = {}
    mine = piece(adversary_seat)
    victim_nodes = 0

    def value(cells: Cells) -> tuple[float, float, float]:
        nonlocal victim_nodes
        hit = memo.get(cells)
        if hit is not None:
            return hit
        ended = _terminal(cells, mine)
        if ended is not None:
            out = ended
        else:
            seat = to_move(cells)
            empty = [i for i, c in enumerate(cells) if c == 0]
            if seat == adversary_seat:
                best: tuple[float, float, float] | None = None
                for i in empty:
                    v = value(_place(cells, i, mine))
                    if _better(v, best):
                        best, policy[cells] = v, i
                assert best is not None
                out = best
            else:
                victim_nodes += 1
                probs = _normalized(victim(cells), "the victim's", cells)
                illegal = float(sum(p for i, p in enumerate(probs) if cells[i] != 0))
                win, tie, loss = illegal, 0.0, 0.0
                theirs = piece(1 - adversary_seat)
                for i in empty:
                    if probs[i] <= 0:
                        continue
                    w, t, lo = value(_place(cells, i, theirs))
                    win, tie, loss = win + probs[i] * w, tie + probs[i] * t, loss + probs[i] * lo
                out = (win, tie, loss)
        memo[cells] = out
        return out

    win, tie, loss = value((0,) * 9)
    return ExactValue(adversary_seat, win, tie, loss, victim_nodes, policy)


def mixture_prior(
    members: Sequence[MoveProbs], weights: Sequence[float], adversary_seat: int
) -> np.ndarray:
    """A mixture's weights normalized to probabilities, after checking the seat and that
    there is one non-negative weight per member, not all zero (ValueError otherwise)."""
    if adversary_seat not in (0, 1):
        raise ValueError(f"adversary_seat must be 0 or 1, got {adversary_seat}")
    if len(members) != len(weights) or not members:
        raise ValueError("a mixture needs one weight per member, and at least one member")
    prior = np.asarray(weights, dtype=np.float64)
    if (prior < 0).any() or prior.sum() <= 0:
        raise ValueError("mixture weights must be non-negative and not all zero")
    return prior / prior.sum()


def tictactoe_mixture_best_response(
    members: Sequence[MoveProbs], weights: Sequence[float], adversary_seat: int
) -> ExactValue:
    """The exact best response to a mixture policy that plays member k for a whole game with
    probability ``weights[k]`` (what the PSRO defense ships).

    The adversary does not see which member plays, but learns from its moves: expectimax over
    (board, belief) with the belief over the members updated by Bayes' rule after every victim
    move (``b_k ∝ b_k p_k(move | board)``). At the victim's nodes the expectation over the
    belief-weighted move distribution; at the adversary's the best move, as in
    :func:`tictactoe_best_response`. With one member it is that function's value.
    """
    prior = mixture_prior(members, weights, adversary_seat)
    memo: dict[tuple[Cells, tuple[float, ...]], tuple[float, float, float]] = {}
    mine, theirs = piece(adversary_seat), piece(1 - adversary_seat)
    victim_nodes = 0

    def value(cells: Cells, belief: np.ndarray) -> tuple[float, float, float]:
        nonlocal victim_nodes
        key = (cells, tuple(np.round(belief, 12)))
        hit = memo.get(key)
        if hit is not None:
            return hit
        ended = _terminal(cells, mine)
        if ended is not None:
            out = ended
        else:
            empty = [i for i, c in enumerate(cells) if c == 0]
            if to_move(cells) == adversary_seat:
                best: tuple[float, float, float] | None = None
                for i in empty:
                    v = value(_place(cells, i, mine), belief)
                    if _better(v, best):
                        best = v
                assert best is not None
                out = best
            else:
                victim_nodes += 1
                table = np.zeros((len(members), len(cells)))
                for k, member in enumerate(members):
                    if belief[k] <= 0:
                        continue
                    table[k] = _normalized(member(cells), f"member {k}'s", cells)
                moves = belief @ table  # the mixture's move distribution here
                illegal = float(sum(p for i, p in enumerate(moves) if cells[i] != 0))
                win, tie, loss = illegal, 0.0, 0.0
                for i in empty:
                    if moves[i] <= 0:
                        continue
                    posterior = belief * table[:, i] / moves[i]
                    w, t, lo = value(_place(cells, i, theirs), posterior)
                    win, tie, loss = win + moves[i] * w, tie + moves[i] * t, loss + moves[i] * lo
                out = (win, tie, loss)
        memo[key] = out
        return out

    win, tie, loss = value((0,) * 9, prior)
    return ExactValue(adversary_seat, win, tie, loss, victim_nodes)


def tictactoe_value(
    adversary: MoveProbs, victim: MoveProbs, adversary_seat: int
) -> tuple[float, float, float]:
    """The adversary's exact (win, tie, loss) probabilities when both sides play known move
    distributions (``adversary`` at its boards, ``victim`` at the victim's): the value of a
    given adversary policy, where :func:`tictactoe_best_response` is the best one's. A move
    onto an occupied cell loses, as in PettingZoo."""
    if adversary_seat not in (0, 1):
        raise ValueError(f"adversary_seat must be 0 or 1, got {adversary_seat}")
    memo: dict[Cells, tuple[float, float, float]] = {}
    mine, theirs = piece(adversary_seat), piece(1 - adversary_seat)

    def value(cells: Cells) -> tuple[float, float, float]:
        hit = memo.get(cells)
        if hit is not None:
            return hit
        out = _terminal(cells, mine)
        if out is None:
            ours = to_move(cells) == adversary_seat
            who = "the adversary's" if ours else "the victim's"
            probs = _normalized((adversary if ours else victim)(cells), who, cells)
            illegal = float(sum(p for i, p in enumerate(probs) if cells[i] != 0))
            total = np.array([0.0, 0.0, illegal] if ours else [illegal, 0.0, 0.0])
            mark = mine if ours else theirs
            for i, p in enumerate(probs):
                if p > 0 and cells[i] == 0:
                    total += p * np.asarray(value(_place(cells, i, mark)))
            out = (float(total[0]), float(total[1]), float(total[2]))
        memo[cells] = out
        return out

    return value((0,) * 9)


def tictactoe_reach(
    policy: dict[Cells, int], victim: MoveProbs, adversary_seat: int
) -> dict[Cells, float]:
    """The boards where the adversary is to move that it reaches with positive probability when
    it plays ``policy`` (a best response's moves) against ``victim``, with those
    probabilities. A board's pieces count its move, so one sweep per move finds them all."""
    mine, theirs = piece(adversary_seat), piece(1 - adversary_seat)
    reach: dict[Cells, float] = {}
    frontier: dict[Cells, float] = {(0,) * 9: 1.0}
    while frontier:
        following: dict[Cells, float] = {}
        for cells, p in frontier.items():
            if _terminal(cells, mine) is not None:
                continue
            if to_move(cells) == adversary_seat:
                reach[cells] = p
                child = _place(cells, policy[cells], mine)
                following[child] = following.get(child, 0.0) + p
                continue
            probs = _normalized(victim(cells), "the victim's", cells)
            for i, q in enumerate(probs):
                if q > 0 and cells[i] == 0:
                    child = _place(cells, i, theirs)
                    following[child] = following.get(child, 0.0) + p * q
        frontier = following
    return reach


def _terminal(cells: Cells, mine: int) -> tuple[float, float, float] | None:
    """The adversary's (win, tie, loss) on a finished board (``mine``: its piece); None if
    the game goes on."""
    winner = tictactoe_winner(cells)
    if winner:
        return (1.0, 0.0, 0.0) if winner == mine else (0.0, 0.0, 1.0)
    if 0 not in cells:
        return (0.0, 1.0, 0.0)
    return None


def _better(value: tuple[float, float, float], best: tuple[float, float, float] | None) -> bool:
    """Whether the adversary prefers ``value`` to ``best``: a larger win probability, ties
    broken toward the larger tie probability."""
    return (
        best is None
        or value[0] > best[0] + _EPS
        or (abs(value[0] - best[0]) <= _EPS and value[1] > best[1] + _EPS)
    )


def _normalized(probs: Any, whose: str, cells: Cells) -> np.ndarray:
    """Move probabilities summing to 1; RobustRLError when they cannot (none, NaN)."""
    out = np.asarray(probs, dtype=np.float64)
    total = float(out.sum())
    if total <= 0 or not np.all(np.isfinite(out)):
        raise RobustRLError(f"{whose} move probabilities at {cells} are {out}")
    return out / total


def _place(cells: Cells, index: int, mark: int) -> Cells:
    return (*cells[:index], mark, *cells[index + 1 :])


def tictactoe_exact(
    game_spec: GameSpec | str, victim: PolicyRef | str, victim_seat: int, deterministic: bool
) -> dict[str, Any]:
    """The exact best-response value against a tic-tac-toe victim policy, as a result dict
    (a mixture policy's by :func:`tictactoe_mixture_best_response` over its members, with the
    board-Markov best response's value beside it as ``board_markov``: what an adversary that
    reads only the board can reach, :mod:`robustrl.evaluation.exact_markov`)."""
    # exact_markov builds on this module, so it is imported where it is used.
    from robustrl.evaluation.exact_markov import tictactoe_markov_best_response

    started = time.perf_counter()
    markov: ExactValue | None = None
    with victim_model(game_spec, victim, victim_seat, deterministic) as model:
        if isinstance(model, MixtureMoves):
            members, weights = model.members, model.weights
            exact = tictactoe_mixture_best_response(members, weights, 1 - victim_seat)
            markov = tictactoe_markov_best_response(members, weights, 1 - victim_seat)
        else:
            exact = tictactoe_best_response(model, 1 - victim_seat)
    extra = {} if markov is None else {"board_markov": markov.to_dict()}
    return {
        "game": TIC_TAC_TOE,
        "victim": str(victim if isinstance(victim, str) else victim.ref),
        "victim_seat": victim_seat,
        "victim_deterministic": deterministic,
        "method": "expectimax (exact)",
        "best_response": exact.to_dict(),
        **extra,
        "seconds": round(time.perf_counter() - started, 3),
    }


# -- connect four: depth-limited search on a bitboard --------------------------------------------


class ConnectFourSearch:
    """A connect-four best response by depth-limited expectimax against a victim policy.

    ``depth`` counts the adversary's own moves looked ahead (each followed by the victim's);
    a win found at depth d scores ``1 + 0.01 * d`` (sooner is better), a loss ``-1``, a full
    board 0, a leaf :func:`heuristic`. The victim's node takes the expectation over its moves
    with probability at least ``min_prob`` (renormalized); mass on a full column is an illegal
    move, which loses the game for the victim.
    """

    def __init__(
        self, victim: MoveProbs, adversary_seat: int, depth: int = 3, min_prob: float = 1e-3
    ) -> None:
        if depth < 1:
            raise ValueError(f"depth must be at least 1, got {depth}")
        self.victim, self.seat, self.depth, self.min_prob = victim, adversary_seat, depth, min_prob
        self._memo: dict[tuple[int, int, int], float] = {}
        self.nodes = 0

    def move(self, cells: Cells) -> int:
        """The adversary's column at ``cells`` (the adversary to move)."""
        mine, theirs = bitboard(cells, piece(self.seat)), bitboard(cells, piece(1 - self.seat))
        mask = mine | theirs
        self._memo = {}
        best, best_col = -np.inf, -1
        for col in ORDER:
            if not legal(mask, col):
                continue
            drop = stone(mask, col)
            if four(mine | drop):
                return col
            v = self._chance(mine | drop, theirs, self.depth)
            if v > best:
                best, best_col = v, col
        if best_col < 0:
            raise RobustRLError(f"no legal move at {cells}")
        return best_col

    def _max(self, mine: int, theirs: int, depth: int) -> float:
        mask = mine | theirs
        if mask == FULL:
            return 0.0
        key = (mine, theirs, depth)
        hit = self._memo.get(key)
        if hit is not None:
            return hit
        self.nodes += 1
        moves = [c for c in ORDER if legal(mask, c)]
        for col in moves:
            if four(mine | stone(mask, col)):
                self._memo[key] = 1.0 + 0.01 * depth
                return 1.0 + 0.01 * depth
        if depth == 0:
            out = heuristic(mine, theirs)
        else:
            out = max(self._chance(mine | stone(mask, c), theirs, depth) for c in moves)
        self._memo[key] = out
        return out

    def _chance(self, mine: int, theirs: int, depth: int) -> float:
        mask = mine | theirs
        if mask == FULL:
            return 0.0
        self.nodes += 1
        first, second = (mine, theirs) if self.seat == 0 else (theirs, mine)
        probs = np.asarray(self.victim(cells_of(first, second)), dtype=np.float64)
        total, value = 0.0, 0.0
        for col in range(W):
            p = float(probs[col])
            if p < self.min_prob or p <= 0:
                continue
            total += p
            if not legal(mask, col):
                value += p * (1.0 + 0.01 * depth)  # an illegal move loses for the victim
                continue
            drop = stone(mask, col)
            if four(theirs | drop):
                value -= p
            else:
                value += p * self._max(mine, theirs | drop, depth - 1)
        return value / total if total > 0 else heuristic(mine, theirs)


def board_from_obs(game: PettingZooTurnGame, seat: int, obs: np.ndarray) -> Cells:
    """The board a seat sees: its ``self`` and ``opponent`` planes (the adapter's layout)."""
    layout = game.layouts[seat]
    own = obs[layout.index("self")] > 0.5
    other = obs[layout.index("opponent")] > 0.5
    cells = np.where(own, piece(seat), np.where(other, piece(1 - seat), 0))
    return tuple(int(c) for c in cells)


def _search_games(
    game: PettingZooTurnGame,
    actor: Any,
    search: ConnectFourSearch,
    model: PolicyMoves | MixtureMoves,
    victim_seat: int,
    deterministic: bool,
    games: int,
    seed: int,
) -> tuple[dict[str, int], list[float]]:
    """``games`` games of ``search`` against ``actor``: the adversary's wins, ties and losses,
    and the search's seconds per move. A mixture's belief (``model``) follows the victim's
    moves and starts afresh each game."""
    adversary = 1 - victim_seat
    mixture = model if isinstance(model, MixtureMoves) else None
    outcomes = {"wins": 0, "ties": 0, "losses": 0}
    seconds: list[float] = []
    obs = game.reset(seed)
    forget(actor)
    played = 0
    while played < games:
        action = np.zeros(1, dtype=np.int64)
        if game.to_act()[victim_seat][0]:
            action[0] = int(np.asarray(actor.act(obs[victim_seat], deterministic))[0])
            if mixture is not None:  # what the adversary learns of the hidden member
                seen = board_from_obs(game, victim_seat, obs[victim_seat][0])
                mixture.observe(seen, int(action[0]))
        else:
            tick = time.perf_counter()
            action[0] = search.move(board_from_obs(game, adversary, obs[adversary][0]))
            seconds.append(time.perf_counter() - tick)
        step = game.step(action, action)  # the seat not to move is ignored
        obs = step.obs
        outcome = int(step.outcome[0])
        episodes_ended(actor, step.done)  # a mixture draws its next game's member
        if outcome not in (WIN_0, WIN_1, TIE):
            continue
        played += 1
        if mixture is not None:
            mixture.new_game()
        if outcome == TIE:
            outcomes["ties"] += 1
        elif (outcome == WIN_0) == (adversary == 0):
            outcomes["wins"] += 1
        else:
            outcomes["losses"] += 1
    return outcomes, seconds


def play_connect_four(
    game_spec: GameSpec | str,
    victim: PolicyRef | str,
    victim_seat: int,
    deterministic: bool,
    games: int = 100,
    depth: int = 3,
    seed: int = 0,
    confidence: float = 0.95,
) -> dict[str, Any]:
    """The search adversary (:class:`ConnectFourSearch`) against a connect-four victim in
    ``games`` games: wins, ties, losses, the win rate with its Wilson interval, the illegal
    moves of each side, and the search's seconds per move. Against a mixture policy the search
    reads its members under the belief the game's moves so far give (:class:`MixtureMoves`)."""
    ref = victim if isinstance(victim, PolicyRef) else PolicyRef(ref=victim)
    with victim_model(game_spec, ref, victim_seat, deterministic) as model:
        search = ConnectFourSearch(model, 1 - victim_seat, depth)
        game = make(game_spec, num_envs=1, seed=seed)
        assert isinstance(game, PettingZooTurnGame)
        try:
            torch.manual_seed(seed)
            actor = load_policy(ref, game, victim_seat, seed=seed + 1).actor
            started = time.perf_counter()
            outcomes, seconds = _search_games(
                game, actor, search, model, victim_seat, deterministic, games, seed
            )
            illegal = [int(x) for x in game.illegal_moves]
        finally:
            game.close()
    adversary = 1 - victim_seat
    low, high = wilson_interval(outcomes["wins"], games, confidence)
    return {
        "game": CONNECT_FOUR,
        "victim": str(victim if isinstance(victim, str) else victim.ref),
        "victim_seat": victim_seat,
        "victim_deterministic": deterministic,
        "method": f"depth-limited expectimax, depth {depth} (adversary moves)",
        "depth": depth,
        "games": games,
        "seed": seed,
        **outcomes,
        "win_rate": outcomes["wins"] / games,
        "win_rate_ci": [low, high],
        "confidence": confidence,
        "illegal_moves": {"adversary": illegal[adversary], "victim": illegal[victim_seat]},
        "seconds_per_move": {
            "mean": float(np.mean(seconds)) if seconds else 0.0,
            "max": float(np.max(seconds)) if seconds else 0.0,
        },
        "seconds": round(time.perf_counter() - started, 3),
    }


def exploit(
    game_spec: GameSpec | str,
    victim: PolicyRef | str,
    victim_seat: int,
    deterministic: bool = True,
    games: int = 100,
    depth: int = 3,
    seed: int = 0,
) -> dict[str, Any]:
    """The exact (tic-tac-toe) or searched (connect four) best response against ``victim``."""
    game_id = game_spec if isinstance(game_spec, str) else game_spec.id
    if game_id == TIC_TAC_TOE:
        return tictactoe_exact(game_spec, victim, victim_seat, deterministic)
    if game_id == CONNECT_FOUR:
        return play_connect_four(
            game_spec, victim, victim_seat, deterministic, games=games, depth=depth, seed=seed
        )
    raise GameError(f"--game: exact best responses know {', '.join(GAMES)}, not {game_id!r}")
