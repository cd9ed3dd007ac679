"""Objects named by import paths ``module:attribute`` (the attribute may be dotted).

External games (``mpe2.simple_push_v3:parallel_env``), ``python:`` policies and the built-in
games' classes are all found this way. Only code the user trusts is ever resolved: the specs
refuse untrusted import paths before anything reaches here.
"""

from __future__ import annotations

import importlib
from typing import Any


def resolve(path: str) -> Any:
    """The object ``path`` names.

    ValueError for a malformed path; the module's own exception (ImportError, or whatever its
    code raised) when it cannot be imported; AttributeError naming the missing part.
    """
    module_name, sep, attr = path.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"{path!r}: expected an import path 'module:attribute'")
    obj: Any = importlib.import_module(module_name)
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            name = getattr(obj, "__name__", obj)
            raise AttributeError(
                f"{type(obj).__name__} {name!r} has no attribute {part!r}"
            ) from None
    return obj
