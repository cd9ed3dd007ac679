"""Methods ``ppo`` and ``guided``: plain retraining rounds, one re-attack each.

Every adversary of the pool weighs the same (``mix / len(pool)`` of the episodes); each round's
hardened victim is re-attacked once, on the defense seed, and that adversary joins the pool.
``guided`` retrains with Algorithm 1 turned around: the guided term aimed black-box at the
victim's opponents (Experiment V of the paper).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from robustrl.attacks.registry import attack_for
from robustrl.attacks.victim import Target
from robustrl.defenses.registry import Defense, register
from robustrl.games import make
from robustrl.specs import GuidedAttackSpec

if TYPE_CHECKING:
    from robustrl.defenses.hardening import DefenseInputs
    from robustrl.policies.recurrent import Trainable
    from robustrl.rl.ppo import Extension


@register
class PPODefense(Defense):
    """Plain PPO retraining on the episode mix."""

    method = "ppo"


@register
class GuidedDefense(Defense):
    """Retraining with the guided attack's term against the victim's opponents."""

    method = "guided"

    def extensions(self, inputs: DefenseInputs, original: Trainable, seed: int) -> list[Extension]:
        """The guided term, black-box, aimed at the opponents' seat and layout: the defense's
        own attack spec when it is guided, else the guided attack's defaults."""
        # Algorithm 1 as the paper's Experiment V retrains (the term in every epoch): the
        # defense's key holds the defended attack's spec, not these settings, so they must
        # never change.
        spec = (
            inputs.attack
            if isinstance(inputs.attack, GuidedAttackSpec)
            else GuidedAttackSpec(term_epochs=None)
        )
        spec = spec.model_copy(update={"whitebox": False})
        with make(inputs.victim.game, num_envs=1) as game:
            opponents = 1 - inputs.victim_seat
            target = Target(opponents, game.layouts[opponents])
            return attack_for(spec).extensions(target, game, seed)
