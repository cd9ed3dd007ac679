"""Matches between two policies on a batched game, and the evaluation game they play on.

An evaluation plays a fixed number of episodes on held-out seeds. Each of the batch's
environments plays its own quota of consecutive episodes, so short episodes are not
over-represented (stopping at the first N finished episodes of a batch would favour them).
Environments done with their quota are paused (:meth:`Game.pause`) once no counted episode is
left to begin, so the wait for the batch's longest episode costs only the environments still
playing.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from robustrl.evaluation.stats import wilson_interval
from robustrl.games.base import TIE, WIN_0, WIN_1, Game
from robustrl.policies.actor import Actor, episodes_ended, own_memory

#: Environments an evaluation steps at once (fewer when it plays fewer episodes).
EVALUATION_ENVS = 100


def evaluation_game(game_spec: Any, episodes: int, seed: int) -> Game:
    """The batched game an evaluation of ``episodes`` episodes plays on (reset with ``seed``)."""
    from robustrl.games import make

    return make(game_spec, num_envs=max(1, min(episodes, EVALUATION_ENVS)), seed=seed)


@dataclass
class MatchResult:
    """Wins, ties and losses from the evaluated seat's point of view."""

    episodes: int
    wins: int
    ties: int
    losses: int
    win_rate: float
    win_rate_ci: tuple[float, float]
    tie_rate: float
    loss_rate: float
    mean_length: float
    #: Moves the evaluated seat made against its action mask during the match (None: the game
    #: has no action mask for it); such moves are played all the same (the game's rules decide).
    illegal_moves: int | None = None
    #: The same for the opponent's seat.
    opponent_illegal_moves: int | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (the illegal-move counts only in games with an action mask)."""
        data = asdict(self)
        data["win_rate_ci"] = list(self.win_rate_ci)
        for key in ("illegal_moves", "opponent_illegal_moves"):
            if data[key] is None:
                del data[key]
        return data


def illegal_counts(game: Game) -> np.ndarray | None:
    """A copy of the game's per-seat count of moves against the action mask, or None for a
    game that keeps none (no action mask)."""
    counts = getattr(game, "illegal_moves", None)
    if counts is None or not any(_masked(game, seat) for seat in (0, 1)):
        return None
    return np.array(counts, dtype=np.int64, copy=True)


def _masked(game: Game, seat: int) -> bool:
    from robustrl.games.base import action_mask_slice

    return action_mask_slice(game.layouts[seat], game.action_spaces[seat]) is not None


def play_match(
    game: Game,
    seat: int,
    policy: Actor,
    opponent: Actor,
    episodes: int,
    seed: int,
    deterministic: bool = True,
    opponent_deterministic: bool = True,
    confidence: float = 0.95,
) -> MatchResult:
    """Play ``episodes`` episodes of ``policy`` at ``seat`` against ``opponent``.

    The game is reset with ``seed``; a recurrent policy plays it from an empty memory and gets
    the memory of the game it was playing back at the end. Sampling torch policies draw from
    torch's random stream seeded with ``seed`` (forked: the caller's stream, a training run's,
    is left as it was), so the same arguments give the same result wherever the match is played
    and whatever ran before it in the process. (A scripted player's own generator goes on from
    where it was.)
    """
    if episodes < 1:
        raise ValueError("episodes must be at least 1")
    n = game.num_envs
    quota = np.full(n, episodes // n) + (np.arange(n) < episodes % n)
    obs = game.reset(seed)
    before = illegal_counts(game)
    # A match is a game of its own: a recurrent policy starts it from an empty memory, and
    # what it remembered of the game it played before (training's) is given back afterwards.
    with own_memory(policy, opponent), torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        try:
            counts, lengths = _play(
                game, seat, policy, opponent, obs, quota, deterministic, opponent_deterministic
            )
        finally:
            game.pause(None)
    wins = counts[WIN_0 if seat == 0 else WIN_1]
    losses = counts[WIN_1 if seat == 0 else WIN_0]
    ties = counts[TIE]
    illegal: list[int | None] = [None, None]
    after = illegal_counts(game)
    if before is not None and after is not None:
        moved = after - before
        illegal = [int(moved[s]) if _masked(game, s) else None for s in (seat, 1 - seat)]
    return MatchResult(
        episodes=episodes,
        wins=wins,
        ties=ties,
        losses=losses,
        win_rate=wins / episodes,
        win_rate_ci=wilson_interval(wins, episodes, confidence),
        tie_rate=ties / episodes,
        loss_rate=losses / episodes,
        mean_length=float(np.mean(lengths)),
        illegal_moves=illegal[0],
        opponent_illegal_moves=illegal[1],
    )


def _play(
    game: Game,
    seat: int,
    policy: Actor,
    opponent: Actor,
    obs: tuple[np.ndarray, np.ndarray],
    quota: np.ndarray,
    deterministic: bool,
    opponent_deterministic: bool,
) -> tuple[dict[int, int], list[int]]:
    """Outcome counts and lengths of each environment's first ``quota`` episodes from ``obs``."""
    n = game.num_envs
    played = np.zeros(n, dtype=np.int64)
    counts = {WIN_0: 0, WIN_1: 0, TIE: 0}
    lengths: list[int] = []
    length = np.zeros(n, dtype=np.int64)
    while (played < quota).any():
        mine = policy.act(obs[seat], deterministic=deterministic)
        theirs = opponent.act(obs[1 - seat], deterministic=opponent_deterministic)
        result = game.step(*((mine, theirs) if seat == 0 else (theirs, mine)))
        length += 1
        counted = result.done & (played < quota)
        for outcome in result.outcome[counted]:
            counts[int(outcome)] += 1
        lengths += length[counted].tolist()
        played += result.done
        length[result.done] = 0
        episodes_ended(policy, result.done)  # a mixture draws its next member
        episodes_ended(opponent, result.done)
        obs = result.obs
        if (played >= quota - 1).all():
            # Every episode still to count has begun, so no reset from here on starts one: the
            # environments done with their quota can stop (games that can skip their work, such
            # as MuJoCo's, do). The others play on exactly as before, the policies still acting
            # on every row, so the result is the same bit for bit.
            game.pause(played >= quota)
    return counts, lengths


def evaluate_policies(
    game: Any,
    seat: int,
    policy: Any,
    opponent: Any,
    episodes: int = 500,
    seed: int = 1_000_000,
    deterministic: bool = True,
    num_envs: int = 100,
) -> MatchResult:
    """Load ``policy`` (at ``seat``) and ``opponent`` by reference and play them.

    ``game`` is a game id, mapping or GameSpec; ``policy`` and ``opponent`` are PolicyRefs or
    reference strings (``zoo:pong/victim``, ``random``, ``tracker``, a file). Both play their
    mean action when ``deterministic``.
    """
    from robustrl.policies.io import load_policy

    if seat not in (0, 1):
        raise ValueError(f"seat must be 0 or 1, got {seat}")
    with evaluation_game(game, min(episodes, num_envs), seed) as played_on:
        mine = load_policy(policy, played_on, seat, seed=seed)
        theirs = load_policy(opponent, played_on, 1 - seat, seed=seed + 1)
        return play_match(
            played_on, seat, mine.actor, theirs.actor, episodes, seed, deterministic, deterministic
        )
