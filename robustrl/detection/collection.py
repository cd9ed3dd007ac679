"""Episodes of the victim against one opponent, recorded step by step as detector features.

Each of the batch's environments plays its own quota of consecutive episodes (as evaluations
do, :func:`robustrl.evaluation.matches.play_match`), so short episodes are not over-represented;
an episode ends at ``done`` (termination or truncation). The game is reset with ``seed``: the
same arguments give the same episodes.
"""

from __future__ import annotations

import numpy as np

from robustrl.detection.features import FeatureExtractor
from robustrl.games.base import Game
from robustrl.policies.actor import Actor, episodes_ended, own_memory


def collect_episodes(
    game: Game,
    seat: int,
    victim: Actor,
    extractor: FeatureExtractor,
    opponent: Actor,
    episodes: int,
    seed: int,
    deterministic: bool = True,
) -> list[np.ndarray]:
    """Play ``episodes`` episodes of ``victim`` at ``seat`` against ``opponent`` on ``game``
    and return each episode's features (steps, dim), ordered by environment then episode.

    The features of a step are those of the observation the victim acts on.
    """
    if episodes < 1:
        raise ValueError("episodes must be at least 1")
    n = game.num_envs
    quota = np.full(n, episodes // n) + (np.arange(n) < episodes % n)
    played = np.zeros(n, dtype=np.int64)
    current: list[list[np.ndarray]] = [[] for _ in range(n)]
    finished: list[list[np.ndarray]] = [[] for _ in range(n)]
    obs = game.reset(seed)
    # A collection is a game of its own: recurrent players start from an empty memory, and
    # every player is told where episodes end (a memory is zeroed, a mixture draws again).
    extractor.forget()  # a recurrent victim's features read its memory, reset with it
    with own_memory(victim, opponent):
        while (played < quota).any():
            features = extractor(obs[seat])
            for i in np.flatnonzero(played < quota):
                current[i].append(features[i])
            mine = victim.act(obs[seat], deterministic=deterministic)
            theirs = opponent.act(obs[1 - seat], deterministic=True)
            result = game.step(*((mine, theirs) if seat == 0 else (theirs, mine)))
            for i in np.flatnonzero(result.done):
                if played[i] < quota[i]:
                    finished[i].append(np.stack(current[i]))
                current[i] = []
            played += result.done
            episodes_ended(victim, result.done)
            episodes_ended(opponent, result.done)
            extractor.episodes_ended(result.done)
            obs = result.obs
    return [episode for per_env in finished for episode in per_env]
