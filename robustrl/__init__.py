"""robustrl: adversarial robustness audits for agents in two-player competitive games.

The public API mirrors the command line: :func:`load_spec` reads and validates a spec file,
:func:`audit`, :func:`attack`, :func:`defend` and :func:`evaluate` run the same machinery as the
commands of the same names and return typed results (the content of their ``--json`` output).
The spec models live in :mod:`robustrl.specs` and the errors in :mod:`robustrl.errors`.
"""

from __future__ import annotations

__version__ = "0.1.0"

from robustrl.api import AuditResult, attack, audit, defend, evaluate
from robustrl.defenses.summary import DefenseResult
from robustrl.errors import RobustRLError, SpecError
from robustrl.specio import load_spec, parse_spec

__all__ = [
    "AuditResult",
    "DefenseResult",
    "RobustRLError",
    "SpecError",
    "__version__",
    "attack",
    "audit",
    "defend",
    "evaluate",
    "load_spec",
    "parse_spec",
]
