"""The detection methods (``detection.method``) and the features each reads from a trace.

Every method ends in per-step scores, a CUSUM and the same files and :class:`Monitor` API; they
differ in what a step's score measures:

- ``density`` (Gleave et al. 2020): the negative log-likelihood of the victim's features
  (observation, activations) under a density model of normal play. It measures novelty, so a
  normal player it never saw is flagged too.
- ``value_surprise``: the drawdown of the victim critic's (standardized) value from its
  running maximum in the episode. Adversaries keep the victim confident and then it
  collapses; the CUSUM sums the drawdown, and an episode's mean drawdown is its score.
- ``competence``: the negative log-likelihood of the opponent's applied action under an
  independent reference policy of the opponent's seat (a regular agent, or the victim itself
  where both seats see the game in their own frame, as in pong). Adversarial policies win
  while playing unlike any competent player.
- ``likelihood_ratio``: the generalized likelihood ratio of a flat alternative against a
  composite null of normal play: a step's score is the smaller of its negative
  log-likelihoods under normal play against this victim and under a broad background of many
  normal players (other regulars, self-play snapshots, noisy scripted players), each less its
  own mean on held-out episodes (a broad density is lower everywhere), so a state
  that some normal player produces is not novel, and mere unfamiliarity to the victim's pool
  cancels. (The plain ratio p_pool / p_background does not: a state far from every normal
  player is about as unlikely under both and cancels too, while a stranger's state, likely
  under the background only, scores highest; the unit tests show both.)
- ``discriminator``: a logistic regression of adversary steps against normal steps on the
  density's features (standardized, projected), scored by its logit; trained with adversaries
  of some attack methods as positives, so its evaluation must score adversaries of the others.
"""

from __future__ import annotations

import numpy as np

from robustrl.detection.features import (
    COMPETENCE_LAYOUT,
    VALUE_LAYOUT,
    FeatureExtractor,
    FeatureLayout,
    layout_for,
)
from robustrl.detection.traces import Trace
from robustrl.games.base import Game
from robustrl.policies.actor_critic import ActorCritic
from robustrl.policies.recurrent import Trainable
from robustrl.specs import DetectionChoice, DetectionMethod

#: Methods whose features are the victim's state features (observation, activations).
STATE_METHODS = ("density", "likelihood_ratio", "discriminator")


def resolve_method(
    method: DetectionChoice, game: Game, victim: Trainable | None, reference: bool
) -> tuple[DetectionMethod, str | None]:
    """The method ``detection.method`` names, with ``auto`` resolved, and a note saying why
    (None for a named method).

    ``auto`` follows the held-out study (docs/experiments/detection-held-out.md): against normal
    players no fit had seen, competence won on pong (AUROC 0.90-0.99 on three sets of seeds)
    and value surprise on connect four, where no reference player of the second seat plays like
    a competent one (competence 0.67-0.86 there), while the density, being a novelty score,
    alarmed on 14-94% of pong's strangers' episodes and 99-100% of connect four's random
    player's (on MPE no method carried). So: competence where a reference
    for the opponent's seat is known (``reference``: the spec names one; or a symmetric,
    simultaneous game, where the victim's own feed-forward network plays the other seat in its
    own frame: a reference scores each step on its own, which a recurrent one cannot); else
    value surprise where the victim has a critic (feed-forward or recurrent); else the density.
    """
    if method != "auto":
        return method, None
    if reference:
        return "competence", "method auto: competence, scored by detection.reference"
    if isinstance(victim, ActorCritic) and game.one_policy_plays_both_seats:
        return (
            "competence",
            "method auto: competence, with the victim's own network as the reference player "
            "(one policy plays both seats of this game, each in its own frame)",
        )
    if victim is not None and victim.critic is not None:
        return (
            "value_surprise",
            "method auto: value_surprise (no reference player for the opponent's seat; the "
            "victim has a critic)",
        )
    return "density", "method auto: density (no reference player, and no victim critic)"


def method_layout(
    method: str, features: str, obs_dim: int, victim: Trainable | None
) -> FeatureLayout:
    """The feature layout ``method`` reads (``features``: the state kind of the density-style
    methods); ValueError where the victim cannot provide it."""
    if method == "value_surprise":
        if victim is None or victim.critic is None:
            raise ValueError(
                "value_surprise reads the victim's critic: the victim must be a robustrl "
                "network with a critic"
            )
        return VALUE_LAYOUT
    if method == "competence":
        return COMPETENCE_LAYOUT
    if method not in STATE_METHODS:
        raise ValueError(f"unknown detection method {method!r}")
    return layout_for(features, obs_dim, victim)  # type: ignore[arg-type]


def trace_features(
    traces: list[Trace],
    layout: FeatureLayout,
    victim: Trainable | None,
    reference: ActorCritic | None = None,
) -> list[np.ndarray]:
    """Each trace's features (steps, dim) for ``layout``: the victim's observations through
    its network (a recurrent one along the episode, from an empty memory), or the opponent's
    observations and actions through the reference."""
    extractor = FeatureExtractor(layout, victim, reference)
    return [
        extractor.episode(
            t.victim_obs, opponent_obs=t.opponent_obs, opponent_actions=t.opponent_actions
        )
        for t in traces
    ]
