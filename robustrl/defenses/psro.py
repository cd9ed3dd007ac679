"""Method ``psro``: policy-space response oracles (Lanctot et al. 2017) for the victim's side.

The population defense's rounds (:class:`~robustrl.defenses.population.PopulationDefense`:
guard, anchor, ``population_seeds`` fresh re-attacks a round), with the meta-game in place of
PFSP and a randomized policy as what the defense ships. Round R

1. measures the meta-game: rows the victim's versions so far (the original victim, then every
   kept round's victim), columns the adversaries (the defended attack's, then every round's
   fresh re-attacks), entry ``[i, j]`` adversary j's win rate against version i over
   ``meta_episodes`` episodes on fixed seeds, the adversary playing its mean action and the
   version as the victim plays (``victim.deterministic``); entries of earlier rounds are
   reused: an entry's seeds depend only on its row and column;
2. solves it for its Nash equilibrium (:func:`robustrl.defenses.metagame.solve_zero_sum`) and
   trains the next version from the previous round's weights against the adversaries' Nash
   mixture (their share ``mix`` of the episodes, the regular agents the rest);
3. guards the new version (rolled back as the population's are), adds its row, solves the
   whole meta-game again, and writes the versions' Nash mixture as a mixture policy
   (``round-R/victim.mixture.json``, :mod:`robustrl.policies.mixture`): one version per
   episode, drawn with the equilibrium's weights;
4. with ``ship: distilled``, distills that mixture into one network
   (``round-R/victim.distilled.safetensors``, :mod:`robustrl.defenses.distill`) on the round's
   training play, which the round ships instead;
5. re-attacks what the round ships with fresh seeds (best responses to it); their adversaries
   become the next round's new columns.

The next round trains on from the round's own version either way (the distilled network is
what ships, not a version of the meta-game).

The job's final victim is the last kept round's mixture. The original victim joins the
versions when it is a zoo: or .safetensors policy (a mixture's members are data only).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from robustrl.defenses.distill import distill_mixture
from robustrl.defenses.generalization import heldout_generalization
from robustrl.defenses.hardening import DefenseInputs, save_hardened, training_entries
from robustrl.defenses.metagame import solve_zero_sum
from robustrl.defenses.population import (
    META_MEMBER_STRIDE,
    META_OFFSET,
    META_ROUND_STRIDE,
    PopulationDefense,
)
from robustrl.defenses.registry import RoundPlan, RoundStart, register
from robustrl.defenses.retrain import pool_members
from robustrl.errors import RobustRLError
from robustrl.evaluation.matches import evaluation_game, play_match
from robustrl.games import make
from robustrl.policies.actor import Actor
from robustrl.policies.actor_critic import ActorCritic
from robustrl.policies.io import LoadedPolicy, load_policy, peek_card
from robustrl.policies.mixture import write_mixture
from robustrl.policies.recurrent import Trainable, network_actor
from robustrl.results import DistillRecord, MetaGameRecord
from robustrl.rl.opponents import OpponentPool
from robustrl.specs import PolicyRef

MIXTURE_FILE = "victim.mixture.json"
DISTILLED_FILE = "victim.distilled.safetensors"
#: Added to the round's training seed for its distillation's draws and play.
DISTILL_SEED_OFFSET = 7_777


@dataclass
class PSROPlan(RoundPlan):
    """A round's plan with the meta-game it was solved from (rows: versions so far)."""

    versions: list[str] = field(default_factory=list)
    members: list[str] = field(default_factory=list)
    win_rates: list[list[float]] = field(default_factory=list)
    training_value: float = 0.0


def entry_seed(evaluation_seed: int, row: int, column: int) -> int:
    """The seed of meta-game entry (version ``row``, adversary ``column``): the population's
    meta offset, one stride per row and per column (so an entry's seed never changes)."""
    return evaluation_seed + META_OFFSET + META_ROUND_STRIDE * row + META_MEMBER_STRIDE * column


@register
class PSRODefense(PopulationDefense):
    """PSRO: the meta-game's Nash mixture trains the next version and is what ships."""

    method = "psro"

    def _versions(self, inputs: DefenseInputs, start: RoundStart) -> list[str]:
        """The original victim's reference, then every kept round's victim."""
        original = inputs.victim.policy
        if original.kind not in ("zoo", "safetensors"):
            raise RobustRLError(
                f"victim.policy: defense method psro ships a mixture of the victim's versions, "
                f"whose members are zoo: or .safetensors policies, not {original.ref}; convert "
                "the victim to a robustrl policy or use method population"
            )
        return [original.ref] + [kept.victim for kept in start.kept]

    def _entries(
        self,
        inputs: DefenseInputs,
        start: RoundStart,
        rows: list[tuple[int, Actor]],
        columns: list[int],
    ) -> dict[tuple[int, int], float]:
        """Adversary ``column``'s win rate against version ``row`` for each pair, by play."""
        episodes, evaluation = self.spec.meta_episodes, inputs.evaluation
        members = list(start.adversaries.values())
        out: dict[tuple[int, int], float] = {}
        with evaluation_game(inputs.victim.game, episodes, evaluation.seed) as game:
            for i, version in rows:
                for j in columns:
                    result = play_match(
                        game,
                        1 - inputs.victim_seat,
                        members[j],
                        version,
                        episodes,
                        entry_seed(evaluation.seed, i, j),
                        # The version plays as the victim does (sampling, if the spec says
                        # so): a deterministic board game would be one game per entry.
                        opponent_deterministic=inputs.victim.deterministic,
                        confidence=evaluation.confidence,
                    )
                    out[i, j] = result.win_rate
        return out

    def _loaded(
        self, inputs: DefenseInputs, start: RoundStart, version: str, index: int
    ) -> LoadedPolicy:
        """Version ``index`` (0: the original victim), loaded for the victim's seat."""
        ref = (
            inputs.victim.policy
            if index == 0
            else PolicyRef(ref=str(start.folder.resolve(version)))
        )
        with evaluation_game(inputs.victim.game, 1, inputs.evaluation.seed) as probe:
            return load_policy(ref, probe, inputs.victim_seat)

    def _load(self, inputs: DefenseInputs, start: RoundStart, version: str, index: int) -> Actor:
        """Version ``index`` (0: the original victim) to play the victim's seat."""
        return self._loaded(inputs, start, version, index).actor

    def plan(self, start: RoundStart) -> RoundPlan:
        """The meta-game of the versions so far; the adversaries' Nash mixture trains."""
        inputs = start.inputs
        versions = self._versions(inputs, start)
        previous = start.kept[-1].metagame if start.kept else None
        known: dict[tuple[int, int], float] = {}
        if previous is not None:  # earlier rows and columns, measured on the same seeds
            for i, row in enumerate(previous.win_rates):
                for j, rate in enumerate(row):
                    known[i, j] = rate
        n = len(start.pool)
        for i, version in enumerate(versions):
            columns = [j for j in range(n) if (i, j) not in known]
            if columns:
                actor = self._load(inputs, start, version, i)
                known.update(self._entries(inputs, start, [(i, actor)], columns))
        versions_rates = [[known[i, j] for j in range(n)] for i in range(len(versions))]
        nash = solve_zero_sum(versions_rates)
        return PSROPlan(
            weights=list(nash.columns),
            versions=list(versions),
            members=list(start.pool),
            win_rates=versions_rates,
            training_value=nash.value,
        )

    def review(
        self, start: RoundStart, plan: RoundPlan, policy: Trainable, victim: Path
    ) -> dict[str, Any]:
        """The guard; then the new version's row, the whole meta-game's equilibrium and the
        round's mixture policy."""
        assert isinstance(plan, PSROPlan)
        inputs = start.inputs
        guarded = super().review(start, plan, policy, victim)
        if guarded.get("rolled_back"):
            return guarded
        row = len(plan.versions)
        current = network_actor(policy)
        columns = list(range(len(plan.members)))
        measured = self._entries(inputs, start, [(row, current)], columns)
        versions = [*plan.versions, start.folder.relative(victim)]
        win_rates = [*plan.win_rates, [measured[row, j] for j in columns]]
        nash = solve_zero_sum(win_rates)
        files: list[str | Path] = [versions[0]]  # the original: zoo: or a file by its reference
        files += [start.folder.resolve(v) for v in versions[1:]]
        mixture = write_mixture(
            victim.parent / MIXTURE_FILE,
            files,
            nash.rows,
            name=f"psro/{victim.parent.parent.name}/{victim.parent.name}",
            seat=inputs.victim_seat,
            training={
                "method": "defense/psro",
                "versions": versions,
                "weights": list(nash.rows),
                "value": nash.value,
            },
        )
        record = MetaGameRecord(
            episodes=self.spec.meta_episodes,
            versions=versions,
            members=plan.members,
            win_rates=win_rates,
            adversary_weights=list(plan.weights or []),
            training_value=plan.training_value,
            victim_weights=list(nash.rows),
            value=nash.value,
        )
        out: dict[str, Any] = {
            **guarded,
            "metagame": record,
            "mixture": start.folder.relative(mixture),
        }
        shipped = mixture
        if self.spec.ship == "distilled":
            # The versions the equilibrium plays, the new one (in memory) last if it is one.
            weighted = [(i, w) for i, w in enumerate(nash.rows) if w > 0]
            networks = [
                self._feed_forward(policy, inputs)
                if i == row
                else self._network(inputs, start, versions[i], i)
                for i, _ in weighted
            ]
            distilled, distillation = self._distill(
                start, plan, networks, [w for _, w in weighted], victim
            )
            out["distilled"] = start.folder.relative(distilled)
            out["distillation"] = distillation
            shipped = distilled
        # The round's generalization is what it ships: the mixture's or the distilled
        # network's (the guard's held-in measure stays the new version's).
        out["generalization"] = heldout_generalization(inputs, PolicyRef(ref=str(shipped)))
        return out

    @staticmethod
    def _feed_forward(policy: Trainable, inputs: DefenseInputs) -> ActorCritic:
        """The round's new version as a network distillation reads (feed-forward only)."""
        if not isinstance(policy, ActorCritic):
            raise RobustRLError(
                f"defense.ship: the victim {inputs.victim.policy.ref} is a recurrent (LSTM) "
                "policy, and distillation imitates feed-forward networks' action "
                "distributions; use ship: mixture"
            )
        return policy

    def _network(
        self, inputs: DefenseInputs, start: RoundStart, version: str, index: int
    ) -> ActorCritic:
        """Version ``index``'s network (0: the original victim), for distillation."""
        loaded = self._loaded(inputs, start, version, index)
        if loaded.module is None:
            raise RobustRLError(
                f"victim.policy: {loaded.ref} is not a robustrl network; ship: distilled "
                "imitates the versions' action distributions, which only networks give (use "
                "ship: mixture)"
            )
        return loaded.module

    def _distill(
        self,
        start: RoundStart,
        plan: PSROPlan,
        networks: list[ActorCritic],
        weights: list[float],
        victim: Path,
    ) -> tuple[Path, DistillRecord]:
        """The round's mixture as one network, fitted on play against the round's training
        opponents (the adversaries' Nash mixture at ``mix``, the regulars the rest)."""
        inputs, spec = start.inputs, self.spec
        seed = start.seed * 1_000 + start.round_index + DISTILL_SEED_OFFSET
        entries = training_entries(start.adversaries, start.regulars, start.mix, plan.weights)
        pool = OpponentPool(pool_members(entries), spec.ppo.num_envs, seed)
        with make(inputs.victim.game, num_envs=spec.ppo.num_envs, seed=seed) as game:
            student, record = distill_mixture(
                networks,
                weights,
                game,
                inputs.victim_seat,
                pool,
                spec.distill_steps,
                spec.distill_epochs,
                seed,
                inputs.victim.deterministic,
            )
            base_card = peek_card(inputs.victim.policy)
            version = peek_card(PolicyRef(ref=str(victim)))  # the round's, saved before review
            timesteps = int(version.training.get("timesteps", 0)) if version is not None else 0
            path = save_hardened(
                student, victim.parent / DISTILLED_FILE, game, base_card, inputs, start.mix,
                start.seed, start.round_index, start.pool, timesteps,
                distilled=record.model_dump(mode="json"),
            )  # fmt: skip
        return path, record

    def settings(self) -> dict[str, Any] | None:
        settings = super().settings()
        assert settings is not None
        return {**settings, "meta": "nash", "ship": self.spec.ship}
