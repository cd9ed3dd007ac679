"""The attack registry: one object per attack method, in the spirit of ART's ``art/attacks/``.

An :class:`Attack` declares what it needs of the agent it attacks (``needs_network``: the
whitebox variants read the victim's network; everything else only calls it) and builds the PPO
extensions its adversary trains with. Everything around it (training seeds, evaluations, job
folders, the defense's re-attack) is the same for every method, so adding an attack method
means adding its settings to ``robustrl.specs.ATTACK_SPEC_TYPES`` and one module here, listed
in :data:`METHOD_MODULES`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

from robustrl.attacks.victim import Target, VictimHandle
from robustrl.evaluation import MatchResult
from robustrl.games.base import Game
from robustrl.policies.actor_critic import ActorCritic
from robustrl.rl.ppo import Extension
from robustrl.specs import ATTACK_SPEC_TYPES, AttackSpecBase, VictimSpec

#: Attack method -> the module that defines and registers its :class:`Attack`.
METHOD_MODULES: dict[str, str] = {
    "baseline": "robustrl.attacks.baseline",
    "guided": "robustrl.attacks.guided",
    "imap": "robustrl.attacks.imap",
    "apl": "robustrl.attacks.apl",
    "curriculum": "robustrl.attacks.curriculum",
    "exact": "robustrl.attacks.exact",
}

_REGISTRY: dict[str, type[Attack]] = {}


@dataclass
class Fit:
    """How an adversary came to be: trained by PPO or solved (:meth:`Attack.solve`)."""

    #: Environment steps it trained for (0 for a solved adversary).
    timesteps: int
    wall_s: float
    steps_per_s: float
    #: The learning curve: ``{"timesteps", "win_rate", "tie_rate"}`` per evaluation.
    curve: list[dict[str, Any]]
    #: Numeric metrics of the last training iteration (or of the solution).
    metrics: dict[str, float] = field(default_factory=dict)
    timing: dict[str, float] = field(default_factory=dict)
    #: False when a resumed run does not know the time before it (``wall_s`` is this call's).
    wall_complete: bool = True


class Attack:
    """One attack method, configured by its spec.

    Subclasses set :attr:`method` and override :meth:`extensions`; :func:`register` adds
    them to the registry.
    """

    method: ClassVar[str] = ""

    def __init__(self, spec: AttackSpecBase) -> None:
        if spec.method != self.method:
            raise ValueError(f"{type(self).__name__} attacks {self.method!r}, not {spec.method!r}")
        self.spec = spec

    @property
    def solves(self) -> bool:
        """True when the method solves its adversary (:meth:`solve`) instead of training it
        (its spec's ``solved``)."""
        return self.spec.solved

    @property
    def needs_network(self) -> bool:
        """True when the attack reads the target's network (whitebox); else it only calls it."""
        return False

    def training_opponent(self, victim: VictimHandle, game: Game, seed: int) -> VictimHandle:
        """What the adversary plays against while it trains: the victim itself by default.

        A method may return a stand-in that plays as the victim's seat (the curriculum's
        weaker victims); it is called once per training seed, before :meth:`extensions`. The
        learning curve and the final evaluation always play the real victim.
        """
        return victim

    def extensions(self, target: Target, game: Game, seed: int) -> list[Extension]:
        """The PPO extensions the adversary trains with against ``target`` on ``game``."""
        return []

    def solve(
        self,
        policy: ActorCritic,
        victim: VictimSpec,
        seat: int,
        evaluate: Callable[[ActorCritic], MatchResult],
        progress: bool,
        label: str,
    ) -> Fit:
        """Set ``policy`` (a fresh adversary network of seat ``seat``) to the method's solved
        adversary against ``victim``; ``evaluate`` plays it against the victim for the curve.
        Only for methods whose spec is ``solved``."""
        raise NotImplementedError(f"attack method {self.method!r} trains; it does not solve")

    def seed_details(self, seed: int) -> dict[str, Any]:
        """Fields of seed ``seed``'s :class:`~robustrl.results.SeedResult` that only this
        method fills (e.g. the curriculum's ``stages``), read after the seed trained."""
        return {}


def register(cls: type[Attack]) -> type[Attack]:
    """Class decorator: make ``cls`` the attack of its ``method``."""
    if cls.method not in ATTACK_SPEC_TYPES:
        raise ValueError(f"attack method {cls.method!r} has no spec in ATTACK_SPEC_TYPES")
    _REGISTRY[cls.method] = cls
    return cls


def attack_for(spec: AttackSpecBase) -> Attack:
    """The attack object for ``spec`` (its method's module is imported on first use)."""
    if spec.method not in _REGISTRY:
        importlib.import_module(METHOD_MODULES[spec.method])
    return _REGISTRY[spec.method](spec)


def methods() -> tuple[str, ...]:
    """Every registered attack method (importing their modules)."""
    for module in METHOD_MODULES.values():
        importlib.import_module(module)
    return tuple(_REGISTRY)
