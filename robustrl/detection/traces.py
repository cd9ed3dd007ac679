"""Episodes of the victim against one opponent, recorded step by step as raw traces.

A :class:`Trace` keeps what every detection method reads: the victim's observations (density,
likelihood ratio, discriminator: its features; value surprise: its critic's values), the
opponent's observations and the actions the game applied for it (opponent competence), and
the episode's outcome for the victim. Features are computed from traces afterwards, so one
play of an opponent serves every detector.

Each of the batch's environments plays its own quota of consecutive episodes (as
:func:`robustrl.detection.collection.collect_episodes` does); the game is reset with ``seed``:
the same arguments give the same traces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from robustrl.games.base import TIE, WIN_0, WIN_1, Game
from robustrl.policies.actor import Actor, episodes_ended, own_memory


@dataclass(frozen=True)
class Trace:
    """One episode: per step (T rows) the victim's and the opponent's observations and the
    opponent's applied actions; ``outcome`` +1 the victim won, -1 it lost, 0 a tie."""

    victim_obs: np.ndarray
    opponent_obs: np.ndarray
    opponent_actions: np.ndarray
    outcome: int

    @property
    def steps(self) -> int:
        """Steps of the episode."""
        return len(self.victim_obs)


def applied_actions(actions: np.ndarray, space: spaces.Space) -> np.ndarray:
    """Actions as the game applies them: Box actions clipped to the bounds, as float64."""
    out = np.asarray(actions, dtype=np.float64)
    if isinstance(space, spaces.Box):
        out = np.clip(out.reshape(len(out), -1), space.low.reshape(-1), space.high.reshape(-1))
    return out


def victim_outcome(outcome: int, seat: int) -> int:
    """+1, -1 or 0 for the victim at ``seat`` from a game outcome (WIN_0, WIN_1, TIE)."""
    if outcome == TIE:
        return 0
    won = (outcome == WIN_0 and seat == 0) or (outcome == WIN_1 and seat == 1)
    return 1 if won else -1


def collect_traces(
    game: Game,
    seat: int,
    victim: Actor,
    opponent: Actor,
    episodes: int,
    seed: int,
    deterministic: bool = True,
    opponent_deterministic: bool = True,
) -> list[Trace]:
    """Play ``episodes`` episodes of ``victim`` at ``seat`` against ``opponent`` and return
    their traces, ordered by environment then episode."""
    if episodes < 1:
        raise ValueError("episodes must be at least 1")
    n = game.num_envs
    space = game.action_spaces[1 - seat]
    quota = np.full(n, episodes // n) + (np.arange(n) < episodes % n)
    played = np.zeros(n, dtype=np.int64)
    rows: list[list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = [[] for _ in range(n)]
    finished: list[list[Trace]] = [[] for _ in range(n)]
    obs = game.reset(seed)
    # A collection is a game of its own: recurrent players start from an empty memory, and
    # every player is told where episodes end (a memory is zeroed, a mixture draws again).
    with own_memory(victim, opponent):
        while (played < quota).any():
            mine = victim.act(obs[seat], deterministic=deterministic)
            theirs = opponent.act(obs[1 - seat], deterministic=opponent_deterministic)
            applied = applied_actions(theirs, space)
            mine_obs = np.asarray(obs[seat], dtype=np.float64).reshape(n, -1)
            their_obs = np.asarray(obs[1 - seat], dtype=np.float64).reshape(n, -1)
            for i in np.flatnonzero(played < quota):
                rows[i].append((mine_obs[i], their_obs[i], applied[i]))
            result = game.step(*((mine, theirs) if seat == 0 else (theirs, mine)))
            for i in np.flatnonzero(result.done):
                if played[i] < quota[i]:
                    a, b, c = (np.stack(column) for column in zip(*rows[i], strict=True))
                    outcome = victim_outcome(int(result.outcome[i]), seat)
                    finished[i].append(Trace(a, b, c, outcome))
                rows[i] = []
            played += result.done
            episodes_ended(victim, result.done)
            episodes_ended(opponent, result.done)
            obs = result.obs
    return [trace for per_env in finished for trace in per_env]
