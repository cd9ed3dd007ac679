"""Population hardening: the meta-distribution over the population and the anchor term.

``method: population`` runs rounds; each round

1. plays every member of the population (the defended attack's adversaries, then every fresh
   re-attack's) against the current victim, ``meta_episodes`` episodes on fixed seeds
   (:func:`meta_win_rates`), and weighs member i by :func:`meta_weights`: prioritized
   fictitious self-play (PFSP, Vinyals et al. 2019, "Grandmaster level in StarCraft II", the
   ``f_hard`` weighting) gives ``(p_i + floor)^2``, normalized, ``p_i`` the member's win rate, so
   the opponents that beat the victim now get most of the adversaries' share ``mix`` of the
   episodes and a beaten one keeps a little (``floor``); ``uniform`` is the plain average;
2. retrains the victim on that mixture (:func:`robustrl.defenses.hardening.harden_round`),
   optionally with :class:`AnchorTerm`, a penalty toward the original victim's actions;
3. is guarded: its held-in generalization (win rate against the training regulars) must keep
   ``retain_target`` of the original victim's, or the round is rolled back and the rounds end;
4. is re-attacked with fresh seeds; their adversaries join the population.

The audit's defense stage runs the rounds (:mod:`robustrl.audit.defense`).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import torch

from robustrl.evaluation.matches import evaluation_game, play_match
from robustrl.policies.actor import Actor
from robustrl.policies.actor_critic import ActorCritic
from robustrl.rl.ppo import Extension
from robustrl.specs import EvalSpec, GameSpec, MetaSolver

if TYPE_CHECKING:
    from robustrl.rl.ppo import PPOTrainer

#: Seed offset of the meta-distribution's matches (apart from the evaluations' offsets), and
#: the strides between rounds and between members.
META_OFFSET = 4_001
META_ROUND_STRIDE = 10_007
META_MEMBER_STRIDE = 59


def meta_weights(win_rates: Sequence[float], meta: MetaSolver, floor: float) -> list[float]:
    """The population members' weights (summing to 1) from their win rates against the victim.

    ``pfsp``: ``w_i = (p_i + floor)^2 / sum_j (p_j + floor)^2`` (equal weights when every term
    is 0: all win rates and the floor 0); ``uniform``: ``1 / n``. ValueError for no members.
    """
    n = len(win_rates)
    if n == 0:
        raise ValueError("the population is empty")
    if meta == "uniform":
        return [1.0 / n] * n
    if meta != "pfsp":
        raise ValueError(f"unknown meta solver {meta!r}")
    raw = [(float(p) + floor) ** 2 for p in win_rates]
    total = sum(raw)
    if total <= 0:
        return [1.0 / n] * n
    return [r / total for r in raw]


def meta_win_rates(
    game_spec: GameSpec,
    victim: Actor,
    victim_seat: int,
    members: Mapping[str, Actor],
    episodes: int,
    evaluation: EvalSpec,
    round_index: int,
) -> dict[str, dict[str, Any]]:
    """Each member's record against ``victim`` (from the member's seat): ``episodes`` episodes
    from seed ``evaluation.seed + META_OFFSET + META_ROUND_STRIDE * round + META_MEMBER_STRIDE *
    i``, member i playing its mean action, as in every evaluation."""
    out: dict[str, dict[str, Any]] = {}
    with evaluation_game(game_spec, episodes, evaluation.seed) as game:
        for i, (name, member) in enumerate(members.items()):
            seed = (
                evaluation.seed
                + META_OFFSET
                + META_ROUND_STRIDE * round_index
                + META_MEMBER_STRIDE * i
            )
            result = play_match(
                game,
                1 - victim_seat,
                member,
                victim,
                episodes,
                seed,
                confidence=evaluation.confidence,
            )
            out[name] = result.to_dict()
    return out


class AnchorTerm(Extension):
    """A penalty toward the original victim's actions while the victim retrains.

    Box actions: ``coef * mean_b ||mu_theta(o_b) - mu_0(o_b)||^2`` over the minibatch's
    observations, mu the actor's mean action (``batch["head"]``); Discrete actions:
    ``coef * mean_b KL(pi_0(.|o_b) || pi_theta(.|o_b))``. ``mu_0`` / ``pi_0`` come from a frozen
    copy of the original victim's network, with its own observation normalizer (so the
    retrained victim's moving normalizer never changes the target). Logged as
    ``anchor/penalty`` (the penalty before ``coef``).
    """

    name = "anchor"

    def __init__(self, original: ActorCritic, coef: float) -> None:
        """:param original: the original victim's network (copied and frozen here).
        :param coef: the penalty's weight (``defense.anchor_coef``)."""
        self.reference = copy.deepcopy(original).eval()
        for param in self.reference.parameters():
            param.requires_grad_(False)
        self.coef = float(coef)
        self.discrete = self.reference.is_discrete

    def penalty(self, head: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        """The penalty (before ``coef``) of the actor's output ``head`` at raw ``obs``."""
        with torch.no_grad():
            target = self.reference.head(obs.to(head.dtype))
        if self.discrete:
            p0 = target.log_softmax(-1)
            log_p = head.log_softmax(-1)
            return (p0.exp() * (p0 - log_p)).sum(-1).mean()
        return (head - target).square().sum(-1).mean()

    def loss(
        self, trainer: PPOTrainer, batch: dict[str, torch.Tensor]
    ) -> tuple[torch.Tensor, dict[str, float]] | None:
        if self.coef == 0:
            return None
        obs = batch["obs"]
        head = batch["head"] if "head" in batch else trainer.policy.head(obs)
        penalty = self.penalty(head, obs)
        return self.coef * penalty, {"penalty": float(penalty.detach())}
