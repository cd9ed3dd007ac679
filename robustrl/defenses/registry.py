"""The defense registry: one object per defense method, as :mod:`robustrl.attacks.registry` is
for attacks.

Every defense runs rounds (:func:`robustrl.audit.defense_rounds.run_chain`): harden the victim from
the previous round's weights against the adversaries and the regular agents, then re-attack
what the round ships with fresh adversaries, which join the adversaries of the next round. A
:class:`Defense` says what differs between methods:

* :meth:`Defense.plan`: how the round weighs its adversaries (and what it records about it);
* :meth:`Defense.extensions`: loss terms the victim retrains with (guided's Algorithm 1, the
  population's anchor);
* :meth:`Defense.review`: what the round measures once its victim is trained (the population's
  guard, PSRO's meta-game and mixture policy);
* :meth:`Defense.reattack_seeds`: the seeds of the round's re-attacks;
* :meth:`Defense.round_record` and :meth:`Defense.job_result`: the typed records the job writes;
* :meth:`Defense.settings`: the method's settings in the stage's summary.

Everything around it (job folders, keys, scheduling, the final measures, the summary table) is
the same for every method, so adding a defense is its settings in
:class:`robustrl.specs.DefenseSpec` (its name in :data:`robustrl.specs.DEFENSE_METHODS`) and one
module here, listed in :data:`METHOD_MODULES`.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from robustrl.specs import DEFENSE_METHODS, DefenseSpec

if TYPE_CHECKING:
    from collections.abc import Mapping

    from robustrl.audit.jobs import JobFolder
    from robustrl.defenses.hardening import DefenseInputs
    from robustrl.policies.actor import Actor
    from robustrl.policies.recurrent import Trainable
    from robustrl.results import DefenseRound, HardenedRound, ReattackRecord
    from robustrl.rl.ppo import Extension

#: Defense method -> the module that defines and registers its :class:`Defense`.
METHOD_MODULES: dict[str, str] = {
    "ppo": "robustrl.defenses.plain",
    "guided": "robustrl.defenses.plain",
    "population": "robustrl.defenses.population",
    "psro": "robustrl.defenses.psro",
}

_REGISTRY: dict[str, type[Defense]] = {}


@dataclass
class RoundStart:
    """What a round's hardening starts from (the arguments of :meth:`Defense.plan`)."""

    inputs: DefenseInputs
    round_index: int
    #: The victim the round starts from (the previous round's, or the original's weights).
    policy: Trainable
    #: The adversaries, loaded to play the victim's opponents (``adversary-i`` -> actor).
    adversaries: Mapping[str, Actor]
    #: The same adversaries' files, relative to the run directory.
    pool: list[str]
    #: The rounds kept so far (the previous round last).
    kept: list[HardenedRound]
    folder: JobFolder
    #: The job's adversarial episode share and defense seed.
    mix: float
    seed: int
    #: The regular training agents, loaded to play the victim's opponents (reference -> actor).
    regulars: Mapping[str, Actor]


@dataclass
class RoundPlan:
    """How a round trains: the adversaries' weights (None: equal) and fields it records."""

    weights: list[float] | None = None
    fields: dict[str, Any] = field(default_factory=dict)


@dataclass
class Chain:
    """The rounds of one (mix, seed) as far as they went."""

    #: Every round's hardening, a rolled-back one included.
    attempted: list[HardenedRound] = field(default_factory=list)
    #: The rounds whose victim was kept.
    kept: list[HardenedRound] = field(default_factory=list)
    rounds: list[DefenseRound] = field(default_factory=list)
    #: A round was rolled back and the rounds stopped.
    stopped: bool = False
    #: The re-attacks of the last kept round (empty: none kept).
    final_reattacks: list[ReattackRecord] = field(default_factory=list)


class Defense:
    """One defense method, configured by its spec.

    Subclasses set :attr:`method` and override the hooks; :func:`register` adds them to the
    registry. The defaults are plain retraining: every adversary weighs the same, one
    re-attack per round on the defense seed, nothing measured between rounds.
    """

    method: ClassVar[str] = ""

    def __init__(self, spec: DefenseSpec) -> None:
        if spec.method != self.method:
            raise ValueError(
                f"{type(self).__name__} defends with {self.method!r}, not {spec.method!r}"
            )
        self.spec = spec

    def plan(self, start: RoundStart) -> RoundPlan:
        """How round ``start.round_index`` weighs its adversaries."""
        return RoundPlan()

    def extensions(self, inputs: DefenseInputs, original: Trainable, seed: int) -> list[Extension]:
        """Loss terms the victim retrains with (``original``: the original victim's network)."""
        return []

    def review(
        self, start: RoundStart, plan: RoundPlan, policy: Trainable, victim: Path
    ) -> dict[str, Any]:
        """Fields of :class:`~robustrl.results.HardenedRound` measured once the round's victim
        (``policy``, saved at ``victim``) is trained; ``rolled_back: True`` discards it. By
        default the round's generalization (against the held-out regulars), for the rounds'
        exploitability curve."""
        from robustrl.defenses.generalization import heldout_generalization

        return {"generalization": heldout_generalization(start.inputs, policy)}

    def reattack_seeds(self, seed: int, round_index: int) -> list[int | None]:
        """The seeds of round ``round_index``'s re-attacks (None: the defense seed, in the
        round's ``reattack`` folder)."""
        return [None]

    def round_record(
        self,
        round_index: int,
        hardened: HardenedRound,
        reattacks: list[ReattackRecord],
        budget: int,
    ) -> DefenseRound:
        """One round as the job's result records it."""
        from robustrl.results import DefenseRound

        return DefenseRound(
            round=round_index,
            victim=hardened.victim,
            retrain=hardened.retrain,
            reattack=reattacks[0] if reattacks else None,
            generalization=hardened.generalization,
        )

    def job_result(
        self, inputs: DefenseInputs, chain: Chain, final_reattacks: list[ReattackRecord]
    ) -> dict[str, Any]:
        """Fields of the job's :class:`~robustrl.results.DefenseJobResult` beyond the common
        ones (``final_reattacks``: the final victim's re-attacks)."""
        return {}

    def total(self, attack_timesteps: int) -> int:
        """The timesteps one (mix, seed) trains, for the stage's progress."""
        seeds = len(self.reattack_seeds(0, 1))
        return self.spec.rounds * (self.spec.timesteps + seeds * attack_timesteps)

    def settings(self) -> dict[str, Any] | None:
        """The method's settings in the stage's summary (``population``); None: none."""
        return None


def register(cls: type[Defense]) -> type[Defense]:
    """Class decorator: make ``cls`` the defense of its ``method``."""
    if cls.method not in DEFENSE_METHODS:
        raise ValueError(f"defense method {cls.method!r} is not in DEFENSE_METHODS")
    _REGISTRY[cls.method] = cls
    return cls


def defense_for(spec: DefenseSpec) -> Defense:
    """The defense object for ``spec`` (its method's module is imported on first use)."""
    if spec.method not in _REGISTRY:
        importlib.import_module(METHOD_MODULES[spec.method])
    return _REGISTRY[spec.method](spec)


def methods() -> tuple[str, ...]:
    """Every registered defense method (importing their modules), in DEFENSE_METHODS' order."""
    for module in METHOD_MODULES.values():
        importlib.import_module(module)
    return tuple(m for m in DEFENSE_METHODS if m in _REGISTRY)
