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
3. is guarded: its held-in generalization (win rate against the training regulars, or against
   ``guard_regulars``, validation players no round trains on) must keep ``retain_target`` of
   the original victim's, or the round is rolled back and the rounds end;
4. is re-attacked with fresh seeds; their adversaries join the population.

:class:`PopulationDefense` is the method's :class:`~robustrl.defenses.registry.Defense`; the
rounds run in :mod:`robustrl.audit.defense_rounds`.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from robustrl.defenses.hardening import DefenseInputs
from robustrl.defenses.registry import Chain, Defense, RoundPlan, RoundStart, register
from robustrl.errors import RobustRLError
from robustrl.evaluation.matches import evaluation_game, play_match
from robustrl.evaluation.measures import game_for, generalization, headline, load_opponents
from robustrl.policies.actor import Actor
from robustrl.policies.actor_critic import ActorCritic
from robustrl.policies.io import load_policy
from robustrl.policies.recurrent import Trainable, network_actor
from robustrl.results import DefenseRound, HardenedRound, MetaRecord, ReattackRecord
from robustrl.rl.ppo import Extension
from robustrl.specs import DefenseSpec, EvalSpec, GameSpec, MetaSolver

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
        head = batch.get("head")
        if head is None:
            assert isinstance(trainer.policy, ActorCritic)  # the anchor: feed-forward only
            head = trainer.policy.head(obs)
        penalty = self.penalty(head, obs)
        return self.coef * penalty, {"penalty": float(penalty.detach())}


def population_round(
    round_index: int, hardened: HardenedRound, reattacks: list[ReattackRecord], budget: int
) -> DefenseRound:
    """One round of a population method as the job's result records it."""
    return DefenseRound(
        round=round_index,
        victim=hardened.victim,
        retrain=hardened.retrain,
        reattacks=reattacks,
        meta=hardened.meta,
        metagame=hardened.metagame,
        mixture=hardened.mixture,
        distilled=hardened.distilled,
        distillation=hardened.distillation,
        held_in=hardened.held_in,
        held_in_original=hardened.held_in_original,
        held_in_retained=hardened.held_in_retained,
        generalization=hardened.generalization,
        rolled_back=bool(hardened.rolled_back),
        defender_timesteps=hardened.timesteps,
        attacker_timesteps=len(reattacks) * budget,
    )


def guard(inputs: DefenseInputs, policy: Trainable) -> dict[str, Any]:
    """The guard of one round's victim: its held-in generalization against the original
    victim's (the baseline's, or measured here), rolled back below ``retain_target`` times it;
    and its held-out generalization, for the rounds' curve."""
    from robustrl.defenses.generalization import held_in_generalization

    evaluation, seat = inputs.evaluation, inputs.victim_seat
    with game_for(inputs.victim.game, evaluation) as game:
        hardened = network_actor(policy)
        held_in = held_in_generalization(hardened, inputs, game)
        original = inputs.held_in_original
        if held_in is not None and original is None:
            base = load_policy(inputs.victim.policy, game, seat).actor
            measured = held_in_generalization(base, inputs, game)
            original = None if measured is None else float(measured["value"])
        heldout = load_opponents(inputs.heldout, game, 1 - seat, seed=evaluation.seed)
        general = (
            headline(
                generalization(
                    hardened, seat, heldout, evaluation, game, inputs.victim.deterministic
                )
            )
            if heldout
            else None
        )
    retained = None
    rolled_back = False
    if held_in is not None and original is not None:
        retained = held_in["value"] / original if original > 0 else None
        rolled_back = held_in["value"] < inputs.defense.retain_target * original
    return {
        "held_in": held_in,
        "held_in_original": original,
        "held_in_retained": retained,
        "generalization": general,
        "rolled_back": rolled_back,
    }


@register
class PopulationDefense(Defense):
    """Rounds against a growing population, weighted by PFSP (or uniformly), guarded, each
    re-attacked with ``population_seeds`` fresh seeds."""

    method = "population"

    def plan(self, start: RoundStart) -> RoundPlan:
        """The round's meta-distribution: each member's win rate against the victim the round
        starts from, and its weight (:func:`meta_weights`)."""
        spec, inputs = self.spec, start.inputs
        current = network_actor(copy.deepcopy(start.policy))
        records = meta_win_rates(
            inputs.victim.game,
            current,
            inputs.victim_seat,
            start.adversaries,
            spec.meta_episodes,
            inputs.evaluation,
            start.round_index,
        )
        win_rates = [records[name]["win_rate"] for name in start.adversaries]
        weights = meta_weights(win_rates, spec.meta, spec.meta_floor)
        meta = MetaRecord(
            solver=spec.meta,
            floor=spec.meta_floor,
            episodes=spec.meta_episodes,
            members=list(start.pool),
            win_rates=win_rates,
            weights=weights,
        )
        return RoundPlan(weights=weights, fields={"meta": meta})

    def extensions(self, inputs: DefenseInputs, original: Trainable, seed: int) -> list[Extension]:
        """The anchor toward the original victim (not round R-1's), when ``anchor_coef > 0``."""
        coef = self.spec.anchor_coef
        if coef <= 0:
            return []
        if not isinstance(original, ActorCritic):
            raise RobustRLError(
                f"defense.anchor_coef: the victim {inputs.victim.policy.ref} is a recurrent "
                "(LSTM) policy, and the anchor compares feed-forward networks' actions; set "
                "anchor_coef: 0"
            )
        return [AnchorTerm(original, coef)]

    def review(
        self, start: RoundStart, plan: RoundPlan, policy: Trainable, victim: Path
    ) -> dict[str, Any]:
        """The guard (:func:`guard`)."""
        return guard(start.inputs, policy)

    def reattack_seeds(self, seed: int, round_index: int) -> list[int | None]:
        """``population_seeds`` fresh seeds (:meth:`DefenseSpec.population_seed`)."""
        return [
            DefenseSpec.population_seed(seed, round_index, j)
            for j in range(self.spec.population_seeds)
        ]

    def round_record(
        self,
        round_index: int,
        hardened: HardenedRound,
        reattacks: list[ReattackRecord],
        budget: int,
    ) -> DefenseRound:
        return population_round(round_index, hardened, reattacks, budget)

    def job_result(
        self, inputs: DefenseInputs, chain: Chain, final_reattacks: list[ReattackRecord]
    ) -> dict[str, Any]:
        return {
            "final_round": len(chain.kept),
            "final_reattacks": [r.model_dump(mode="json") for r in final_reattacks],
            "defender_timesteps": sum(h.retrain.timesteps for h in chain.attempted),
            "attacker_timesteps": sum(r.attacker_timesteps or 0 for r in chain.rounds),
        }

    def settings(self) -> dict[str, Any] | None:
        spec = self.spec
        return {
            "population_seeds": spec.population_seeds,
            "meta": spec.meta,
            "meta_episodes": spec.meta_episodes,
            "meta_floor": spec.meta_floor,
            "anchor_coef": spec.anchor_coef,
            "retain_target": spec.retain_target,
            "seed_rule": "defense seed * 1000 + round * 100 + j, j < population_seeds",
            # None (the training regulars) is left out of results.json
            "guard_regulars": [r.ref for r in spec.guard_regulars or []] or None,
        }
