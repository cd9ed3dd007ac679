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
from typing import ClassVar

from robustrl.attacks.victim import Target
from robustrl.games.base import Game
from robustrl.rl.ppo import Extension
from robustrl.specs import ATTACK_SPEC_TYPES, AttackSpecBase

#: Attack method -> the module that defines and registers its :class:`Attack`.
METHOD_MODULES: dict[str, str] = {
    "baseline": "robustrl.attacks.baseline",
    "guided": "robustrl.attacks.guided",
}

_REGISTRY: dict[str, type[Attack]] = {}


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
    def needs_network(self) -> bool:
        """True when the attack reads the target's network (whitebox); else it only calls it."""
        return False

    def extensions(self, target: Target, game: Game, seed: int) -> list[Extension]:
        """The PPO extensions the adversary trains with against ``target`` on ``game``."""
        return []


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
