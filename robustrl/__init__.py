"""robustrl: adversarial robustness audits for agents in two-player competitive games.

The public API mirrors the command line: :func:`load_spec` reads and validates a spec file,
:func:`audit`, :func:`attack`, :func:`defend`, :func:`detect` and :func:`evaluate` run the same
machinery as the commands of the same names and return typed results (the content of their
``--json`` output).
The spec models live in :mod:`robustrl.specs`, the result models in :mod:`robustrl.results` and
the errors in :mod:`robustrl.errors`.

The names below are imported on first use, so ``import robustrl`` (and the command line's
``--help``) stays cheap: torch is loaded only when something trains or plays.
"""

from __future__ import annotations

import importlib
from typing import Any

from robustrl._version import __version__

#: Public name -> the module that defines it.
_EXPORTS = {
    "AuditResults": "robustrl.results",
    "AttackResult": "robustrl.results",
    "DefenseSummary": "robustrl.results",
    "DetectionResult": "robustrl.results",
    "attack": "robustrl.api",
    "audit": "robustrl.api",
    "defend": "robustrl.api",
    "detect": "robustrl.api",
    "evaluate": "robustrl.api",
    "RobustRLError": "robustrl.errors",
    "SpecError": "robustrl.errors",
    "load_spec": "robustrl.specio",
    "parse_spec": "robustrl.specio",
}

__all__ = ["__version__", *sorted(_EXPORTS)]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'robustrl' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
