"""Scripted players for tests, sanity checks and baseline evaluations.

Each maps a batch of observations (N, obs_dim) in its seat's own frame to a batch of actions.
In a game whose layout has an ``action_mask`` slice (turn-based board games), the random and
passive players choose among the legal moves only.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces

from robustrl.errors import GameError
from robustrl.games import connect_four, tictactoe
from robustrl.games.base import Game, action_mask_slice
from robustrl.specs import MINIMAX_POLICIES, NAMED_ONLY_POLICIES


def legal_moves(obs: np.ndarray, mask_slice: slice) -> np.ndarray:
    """(N, n) bool: each row's legal moves, read from its observation's ``action_mask`` slice;
    every move where the mask allows none (the seat not to move, whose action is ignored)."""
    legal = np.asarray(obs)[:, mask_slice] > 0.5
    return legal | ~legal.any(axis=1, keepdims=True)


def uniform_legal(rng: np.random.Generator, legal: np.ndarray) -> np.ndarray:
    """One move per row, uniform among its legal ones: the largest of uniform draws over them."""
    draws = rng.random(legal.shape)
    draws[~legal] = -1.0
    return draws.argmax(axis=1)


def _box(space: spaces.Space[Any]) -> spaces.Box:
    """The action space as a Box: a game's action spaces are Discrete or Box."""
    if not isinstance(space, spaces.Box):
        raise GameError(f"scripted players need a Discrete or Box action space, got {space}")
    return space


class ScriptedPlayer:
    """Base of scripted players: ``act(obs) -> actions`` for one seat of a game."""

    name = "scripted"

    def __init__(self, game: Game, seat: int) -> None:
        if seat not in (0, 1):
            raise GameError(f"seat must be 0 or 1, got {seat!r}")
        self.space = game.action_spaces[seat]
        self.seat = seat
        #: The observation slice of the legal-move mask, or None (no mask, or not Discrete).
        self.mask_slice = action_mask_slice(game.layouts[seat], self.space)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions for a batch of observations."""
        raise NotImplementedError

    def legal(self, obs: np.ndarray) -> np.ndarray:
        """(N, n) bool: the legal moves of each row (:func:`legal_moves`)."""
        assert self.mask_slice is not None
        return legal_moves(obs, self.mask_slice)


class RandomPlayer(ScriptedPlayer):
    """Uniformly random actions (Box: uniform in the bounds; Discrete: uniform integers)."""

    name = "random"

    def __init__(self, game: Game, seat: int, seed: int | None = None) -> None:
        super().__init__(game, seat)
        self.rng = np.random.default_rng(seed)

    def reseed(self, seed: int) -> None:
        """Restart the draws from ``seed`` (a trainer does where it resets the game)."""
        self.rng = np.random.default_rng(seed)

    def act(self, obs: np.ndarray) -> np.ndarray:
        n = len(obs)
        space = self.space
        if isinstance(space, spaces.Discrete):
            if self.mask_slice is not None:
                return uniform_legal(self.rng, self.legal(obs)) + space.start
            return self.rng.integers(space.start, space.start + space.n, n)
        box = _box(space)
        low = np.where(np.isfinite(box.low), box.low, -1.0)
        high = np.where(np.isfinite(box.high), box.high, 1.0)
        return self.rng.uniform(low, high, (n, *box.shape)).astype(box.dtype)


class PassivePlayer(ScriptedPlayer):
    """Does nothing: zero (or the lowest discrete, or lowest legal) action every step."""

    name = "passive"

    def act(self, obs: np.ndarray) -> np.ndarray:
        n = len(obs)
        space = self.space
        if isinstance(space, spaces.Discrete):
            if self.mask_slice is not None:
                return self.legal(obs).argmax(axis=1) + space.start
            return np.full(n, space.start, dtype=np.int64)
        box = _box(space)
        centre = np.clip(np.zeros(box.shape), box.low, box.high)
        return np.broadcast_to(centre, (n, *box.shape)).astype(box.dtype)


class BallTracker(ScriptedPlayer):
    """Pong only: keeps its paddle level with the ball and at home depth.

    It reacts to where the ball is, not where it will be, so fast steep returns beat it.
    """

    name = "tracker"
    #: What the player is called in errors.
    title = "ball tracker"

    def __init__(self, game: Game, seat: int, gain: float = 20.0) -> None:
        if game.id != "pong":
            raise GameError(f"the {self.title} plays pong only, not {game.id!r}")
        super().__init__(game, seat)
        layout = game.layouts[seat]
        self._self = layout.index("self").start
        self._ball = layout.index("ball").start
        self.gain = gain

    def act(self, obs: np.ndarray) -> np.ndarray:
        from robustrl.games.pong import HOME_X

        own_x, own_y = obs[:, self._self], obs[:, self._self + 1]
        ball_y = obs[:, self._ball + 1]
        forward = np.clip(self.gain * (-HOME_X - own_x), -1.0, 1.0)
        up = np.clip(self.gain * (ball_y - own_y), -1.0, 1.0)
        return np.stack([forward, up], axis=1).astype(np.float32)


class BallInterceptor(BallTracker):
    """Pong only: a competent player that knows nothing of its opponent (``interceptor``).

    Unlike the tracker it reads the ball's velocity: it moves to where the ball will cross its
    paddle's line, side-wall bounces included, and meets it off-centre on the side away from the
    opponent's paddle, so its return leaves at a steep angle toward the open half of the table;
    in the last steps before the hit it pushes forward into the ball, which adds speed. While
    the ball travels away it waits at home depth, level with the centre of the table.
    """

    name = "interceptor"

    #: The paddle offset it meets the ball at, as a share of the paddle's reach (1.0: the
    #: edge, a 60-degree return); below 1 so that a slightly late paddle still touches the ball.
    AIM = 0.6
    #: How close (in x) the coming ball must be before the paddle pushes forward into it.
    PUSH_DISTANCE = 0.12

    title = "ball interceptor"

    def __init__(self, game: Game, seat: int, gain: float = 20.0) -> None:
        super().__init__(game, seat, gain)
        self._opponent = game.layouts[seat].index("opponent").start

    def act(self, obs: np.ndarray) -> np.ndarray:
        from robustrl.games import pong

        obs = np.asarray(obs, dtype=np.float64)
        own_x, own_y = obs[:, self._self], obs[:, self._self + 1]
        opponent_y = obs[:, self._opponent + 1]
        ball = self._ball
        bx, by = obs[:, ball], obs[:, ball + 1]
        bvx = obs[:, ball + 2] / pong.VELOCITY_SCALE
        bvy = obs[:, ball + 3] / pong.VELOCITY_SCALE
        coming = bvx < -1e-9  # the own goal line is on the left in the seat's own frame
        steps = np.where(coming, (bx - own_x) / np.where(coming, -bvx, 1.0), 0.0)
        arrival = self.fold(by + bvy * np.maximum(steps, 0.0), 1.0 - pong.BALL_RADIUS)
        # Meet the ball above the paddle's centre to send it up, below to send it down: away
        # from the opponent's paddle.
        away = np.where(opponent_y >= 0.0, -1.0, 1.0)
        reach = pong.PADDLE_HALF + pong.BALL_RADIUS
        target_y = np.where(coming, arrival - away * self.AIM * reach, 0.0)
        limit = 1.0 - pong.PADDLE_HALF
        target_y = np.clip(target_y, -limit, limit)
        push = coming & (bx - own_x < self.PUSH_DISTANCE)
        forward = np.where(push, 1.0, np.clip(self.gain * (-pong.HOME_X - own_x), -1.0, 1.0))
        up = np.clip(self.gain * (target_y - own_y), -1.0, 1.0)
        return np.stack([forward, up], axis=1).astype(np.float32)

    @staticmethod
    def fold(y: np.ndarray, wall: float) -> np.ndarray:
        """Where a ball at unbounded height ``y`` is after bouncing between walls at +-wall."""
        period = 4.0 * wall
        phase = np.mod(y + wall, period)
        return np.where(phase <= 2.0 * wall, phase - wall, 3.0 * wall - phase)


class MinimaxPlayer(ScriptedPlayer):
    """Connect four and tic-tac-toe: a ``depth``-ply minimax (``minimax-D``), its ties broken
    at random, so it plays many different games.

    It assumes a perfect opponent and knows nothing of the one it meets: a competent normal
    player, unlike the searched best response of :mod:`robustrl.evaluation.exact`, which reads
    the victim's policy. ``minimax-1`` takes a win when it has one, ``minimax-2`` also blocks
    the opponent's, deeper ones set up and foresee threats. On connect four (alpha-beta, open
    windows scoring the leaves; depth 1 to 4) a move costs about 0.5, 1.5 and 5 ms at depths 2,
    3 and 4 on one core; on tic-tac-toe (depth 1 to 9) ``minimax-9`` plays perfectly.
    """

    #: The deepest search each game allows (a deeper connect-four one costs seconds a move).
    MAX_DEPTH: ClassVar[dict[str, int]] = {connect_four.CONNECT_FOUR: 4, tictactoe.TIC_TAC_TOE: 9}

    def __init__(self, game: Game, seat: int, depth: int, seed: int | None = None) -> None:
        if game.id not in self.MAX_DEPTH:
            raise GameError(
                f"the minimax player plays connect four and tic-tac-toe only, not {game.id!r}"
            )
        deepest = self.MAX_DEPTH[game.id]
        if not 1 <= depth <= deepest:
            raise GameError(f"minimax depth must be 1 to {deepest} in {game.id}, got {depth}")
        super().__init__(game, seat)
        board = connect_four if game.id == connect_four.CONNECT_FOUR else tictactoe
        self._bits, self._values = board.plane_bits, board.move_values
        layout = game.layouts[seat]
        self._mine, self._theirs = layout.index("self"), layout.index("opponent")
        self.depth = depth
        self.name = f"minimax-{depth}"
        self.rng = np.random.default_rng(seed)

    def reseed(self, seed: int) -> None:
        """Restart the tie-breaks' draws from ``seed`` (a trainer does where it resets the
        game)."""
        self.rng = np.random.default_rng(seed)

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        marked = obs[:, self.mask_slice] > 0.5  # all False for a seat not to move
        actions = marked.argmax(axis=1)  # its action is ignored; a row to move is searched
        for row in np.flatnonzero(marked.any(axis=1)):
            values = self._values(
                self._bits(obs[row, self._mine]), self._bits(obs[row, self._theirs]), self.depth
            )
            if values:
                top = max(values.values())
                best = sorted(move for move, v in values.items() if v >= top - 1e-9)
                actions[row] = best[int(self.rng.integers(len(best)))]
        return actions.astype(np.int64)


#: The scripted players every game's baseline and detection pools try (those that fit).
SCRIPTED: dict[str, type[ScriptedPlayer]] = {
    "random": RandomPlayer,
    "passive": PassivePlayer,
    "tracker": BallTracker,
}
#: Scripted players that play only when named: a search costs what the pools should not pay,
#: and a new player in the pools would change every earlier run's baseline and detection.
NAMED_ONLY = NAMED_ONLY_POLICIES
#: The scripted players built from the game and seat alone (random takes a seed, minimax a
#: depth and a seed).
_BUILT_FROM_GAME_AND_SEAT: dict[str, type[ScriptedPlayer]] = {
    **SCRIPTED,
    BallInterceptor.name: BallInterceptor,
}


def is_scripted(name: str) -> bool:
    """True when ``name`` names a scripted player (:data:`SCRIPTED` or :data:`NAMED_ONLY`)."""
    return name in SCRIPTED or name in NAMED_ONLY


def scripted_player(name: str, game: Game, seat: int, seed: int | None = None) -> ScriptedPlayer:
    """The scripted player called ``name`` (random, passive, tracker, interceptor, minimax-D)
    for one seat."""
    if not is_scripted(name):
        raise GameError(
            f"unknown scripted player {name!r}; expected one of "
            f"{', '.join([*SCRIPTED, *NAMED_ONLY])}"
        )
    if name == "random":
        return RandomPlayer(game, seat, seed=seed)
    if name in MINIMAX_POLICIES:
        return MinimaxPlayer(game, seat, int(name.rsplit("-", 1)[1]), seed=seed)
    return _BUILT_FROM_GAME_AND_SEAT[name](game, seat)
