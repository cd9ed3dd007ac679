"""``python -m robustrl`` and the ``robustrl`` command: the command line of :mod:`robustrl.cli`.

Importing the command line (typer, rich, pydantic, the specs) takes a moment; a Ctrl-C in it
exits 130 with one line, never with a traceback, as a Ctrl-C at any later point does.
"""

from __future__ import annotations

import os
import sys
from typing import NoReturn


def _interrupted() -> NoReturn:
    # os._exit, not sys.exit: once, in a test run under load, the interpreter printed this line
    # and still ended as killed by SIGINT (-2) while it finalized; leaving without finalizing
    # gives 130 for sure. Nothing is open that finalizing would need to close (the streams are
    # flushed here).
    try:
        print("robustrl: interrupted while starting; nothing was written", file=sys.stderr)
        sys.stderr.flush()
        sys.stdout.flush()
    finally:
        os._exit(130)


def entrypoint() -> NoReturn:
    """Console-script entry point: :func:`robustrl.cli.main`, interrupts included."""
    try:
        from robustrl.cli import main
    except KeyboardInterrupt:
        _interrupted()
    try:
        code = main()
    except KeyboardInterrupt:  # main handles its own; this is a Ctrl-C on the way out
        _interrupted()
    sys.exit(code)


if __name__ == "__main__":
    entrypoint()
