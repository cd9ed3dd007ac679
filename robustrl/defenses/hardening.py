"""Hardening the victim: one round of retraining on an episode mix, saved as a normal policy.

In a round the victim is retrained (from the previous round's weights) with PPO and the
method's loss terms (guided: Algorithm 1 turned around; population: the anchor), each episode
against an adversary from the pool with probability ``mix`` (weighted as the method plans it:
population's meta-distribution, PSRO's Nash mixture) and against a regular training agent
otherwise. The methods are :mod:`robustrl.defenses.registry`'s.
The round's victim is saved as a normal policy whose card records the defense. The audit's
defense stage runs the rounds of one (mix, seed), each followed by a fresh re-attack, and
measures what the hardened victim kept (:mod:`robustrl.audit.defense`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from robustrl.games.base import Game
from robustrl.policies.actor import Actor
from robustrl.policies.card import PolicyCard
from robustrl.policies.io import save_policy
from robustrl.policies.recurrent import Trainable
from robustrl.results import ReattackRecord
from robustrl.rl.ppo import Extension
from robustrl.specs import AttackSpecBase, DefenseSpec, EvalSpec, VictimSpec

from .retrain import RetrainResult, pool_members, retrain_policy

VICTIM_FILE = "victim.safetensors"


@dataclass(frozen=True)
class DefenseInputs:
    """Everything a defense job depends on besides its mix and seed (picklable)."""

    victim: VictimSpec
    victim_seat: int
    #: The attack whose adversaries fill the pool, and which re-attacks every hardened victim.
    attack: AttackSpecBase
    #: The adversary pool: paths relative to the run directory.
    adversaries: tuple[str, ...]
    regulars: tuple[str, ...]
    heldout: tuple[str, ...]
    defense: DefenseSpec
    evaluation: EvalSpec
    #: Method population's guard: the original victim's win rate against the training
    #: regulars (the baseline's); None: measured by the job. Not part of any key: it follows
    #: from the victim, the regulars and the evaluation, which are.
    held_in_original: float | None = None
    #: Methods population and psro: ``defense.guard_regulars``, the players the guard reads
    #: instead of the training regulars (empty: the training regulars).
    guard_regulars: tuple[str, ...] = ()
    #: Method population: the defended attack's seeds against the original victim (each a
    #: re-attack record with its seed), the final victim's re-attacks when round 1 is rolled
    #: back. Not part of any key (they follow from the adversaries, which are).
    original_reattacks: tuple[ReattackRecord, ...] = ()


def mix_folder(mix: float) -> str:
    """The folder name of one mix: ``mix-0.50``."""
    return f"mix-{mix:.2f}"


def training_entries(
    adversaries: Mapping[str, Actor],
    regulars: Mapping[str, Actor],
    mix: float,
    adversary_weights: Sequence[float] | None = None,
) -> list[tuple[str, Actor, float]]:
    """A round's training opponents as ``(name, actor, weight)``: each adversary
    ``mix / len(adversaries)`` (or ``mix * adversary_weights[i]``, which sum to 1), each
    regular agent ``(1 - mix) / len(regulars)``."""
    if adversary_weights is None:  # exactly as before the population defense existed
        entries = [(name, actor, mix / len(adversaries)) for name, actor in adversaries.items()]
    else:
        if len(adversary_weights) != len(adversaries):
            raise ValueError(
                f"{len(adversary_weights)} adversary weights for {len(adversaries)} adversaries"
            )
        entries = [
            (name, actor, mix * float(w))
            for (name, actor), w in zip(adversaries.items(), adversary_weights, strict=True)
        ]
    if regulars:
        entries += [(name, actor, (1.0 - mix) / len(regulars)) for name, actor in regulars.items()]
    return entries


def harden_round(
    policy: Trainable,
    inputs: DefenseInputs,
    mix: float,
    seed: int,
    round_index: int,
    adversaries: Mapping[str, Actor],
    regulars: Mapping[str, Actor],
    out: Path,
    progress: bool = True,
    adversary_weights: Sequence[float] | None = None,
    extensions: Sequence[Extension] = (),
) -> tuple[Trainable, RetrainResult]:
    """Retrain ``policy`` for one round against ``mix`` adversaries / ``1 - mix`` regulars.

    Each adversary gets weight ``mix / len(adversaries)`` (or ``mix * adversary_weights[i]``,
    the population defense's meta-distribution, which sums to 1), each regular agent
    ``(1 - mix) / len(regulars)``; the run's checkpoints land in ``out``. ``extensions`` are
    the method's loss terms (:meth:`robustrl.defenses.registry.Defense.extensions`).
    """
    entries = training_entries(adversaries, regulars, mix, adversary_weights)
    label = f"defense mix {mix:.2f} seed {seed}" + (
        f" round {round_index}" if inputs.defense.rounds > 1 else ""
    )
    return retrain_policy(
        policy,
        inputs.victim.game,
        inputs.victim_seat,
        pool_members(entries),
        inputs.defense.ppo,
        inputs.defense.timesteps,
        seed * 1_000 + round_index,
        out,
        warmup_steps=inputs.defense.value_warmup_steps,
        progress=progress,
        label=label,
        extensions=list(extensions),
    )


def save_hardened(
    policy: Trainable,
    path: Path,
    game: Game,
    base_card: PolicyCard | None,
    inputs: DefenseInputs,
    mix: float,
    seed: int,
    round_index: int,
    adversaries: Sequence[str],
    timesteps: int,
    distilled: dict[str, object] | None = None,
) -> Path:
    """Save a round's victim as a normal policy whose card records the defense (and, for a
    network distilled from the round's mixture, ``distilled``: how)."""
    seat = inputs.victim_seat
    name = f"hardened/{mix_folder(mix)}/seed-{seed}/round-{round_index}"
    card = PolicyCard.of(
        policy,
        inputs.victim.game.model_dump(mode="json"),
        seat,
        list(game.observation_spaces[seat].shape),
        name=name if distilled is None else f"{name}/distilled",
        training={
            "method": f"defense/{inputs.defense.method}",
            "timesteps": timesteps,
            "seed": seed,
            "defense": {
                "mix": mix,
                "round": round_index,
                "base_victim": inputs.victim.policy.ref,
                "adversaries": list(adversaries),
                "regulars": list(inputs.regulars),
                # a round's victim is the same file whatever rounds follow it
                "spec": inputs.defense.round_fields(),
            },
            "previous": base_card.training if base_card is not None else None,
            **({} if distilled is None else {"distilled": distilled}),
        },
    )
    return save_policy(policy, path, card)
