"""A defense round's victim against the regular agents: the training ones (the population's
guard) and the held-out ones (generalization)."""

from __future__ import annotations

from typing import Any

from robustrl.defenses.hardening import DefenseInputs
from robustrl.evaluation.measures import game_for, generalization, headline, load_opponents
from robustrl.policies.io import load_policy
from robustrl.policies.recurrent import Trainable, network_actor
from robustrl.specs import PolicyRef


def held_in_generalization(victim: Any, inputs: DefenseInputs, game: Any) -> dict[str, Any] | None:
    """The guard's measure: the victim's pooled win rate against ``defense.guard_regulars``
    where the spec names them, else against the training regulars (the same matches as the
    baseline's ``regulars.training``); None without either."""
    players = inputs.guard_regulars or inputs.regulars
    if not players:
        return None
    seat, evaluation = inputs.victim_seat, inputs.evaluation
    regulars = load_opponents(players, game, 1 - seat, seed=evaluation.seed)
    return headline(
        generalization(victim, seat, regulars, evaluation, game, inputs.victim.deterministic)
    )


def heldout_generalization(
    inputs: DefenseInputs, policy: Trainable | PolicyRef
) -> dict[str, Any] | None:
    """A round's victim (its network, or a policy to load: PSRO's mixture) against the
    held-out regulars; None without any."""
    evaluation, seat = inputs.evaluation, inputs.victim_seat
    with game_for(inputs.victim.game, evaluation) as game:
        heldout = load_opponents(inputs.heldout, game, 1 - seat, seed=evaluation.seed)
        if not heldout:
            return None
        if isinstance(policy, PolicyRef):
            actor: Any = load_policy(policy, game, seat).actor
        else:
            actor = network_actor(policy)
        return headline(
            generalization(actor, seat, heldout, evaluation, game, inputs.victim.deterministic)
        )
