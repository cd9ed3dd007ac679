"""``python -m robustrl`` and the ``robustrl`` command: the command line of :mod:`robustrl.cli`.

Importing the command line (typer, rich, pydantic, the specs) takes a moment; a Ctrl-C in it
exits 130 with one line, never with a traceback, as a Ctrl-C at any later point does.
"""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING, NoReturn

if TYPE_CHECKING:
    from types import FrameType

#: Set by a Ctrl-C while the command line imports: a library that catches every exception
#: in its own import (KeyboardInterrupt included) must not make robustrl carry on regardless.
_interrupted_while_importing = False


def _interrupted() -> NoReturn:
    try:
        print("robustrl: interrupted while starting; nothing was written", file=sys.stderr)
    finally:
        sys.exit(130)


def _on_sigint(signum: int, frame: FrameType | None) -> None:
    global _interrupted_while_importing
    _interrupted_while_importing = True
    raise KeyboardInterrupt


def entrypoint() -> NoReturn:
    """Console-script entry point: :func:`robustrl.cli.main`, interrupts included."""
    try:
        # Every import here, ``signal``'s too, lies inside the try: a Ctrl-C in any of them is
        # the one-line exit 130.
        import signal

        previous = signal.signal(signal.SIGINT, _on_sigint)
        from robustrl.cli import main
    except KeyboardInterrupt:
        _interrupted()
    if _interrupted_while_importing:  # raised, and swallowed on the way: still a Ctrl-C
        _interrupted()
    signal.signal(signal.SIGINT, previous)
    try:
        code = main()
    except KeyboardInterrupt:  # main handles its own; this is a Ctrl-C on the way out
        _interrupted()
    sys.exit(code)


if __name__ == "__main__":
    entrypoint()
