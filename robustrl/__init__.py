"""robustrl: adversarial robustness audits for agents in two-player competitive games.

The public API mirrors the command line: :func:`load_spec` reads and validates a spec file;
the spec models live in :mod:`robustrl.specs` and the errors in :mod:`robustrl.errors`.
"""

from __future__ import annotations

__version__ = "0.1.0"

from robustrl.errors import RobustRLError, SpecError
from robustrl.specio import load_spec, parse_spec

__all__ = ["RobustRLError", "SpecError", "__version__", "load_spec", "parse_spec"]
