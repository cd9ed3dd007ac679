"""The guard around every call into a loaded policy: what a broken policy does becomes one error.

A victim or opponent is code and weights that robustrl did not write. :class:`GuardedActor` wraps
any :class:`~robustrl.policies.actor.Actor` with the policy's reference, its seat and the seat's
action space, and turns whatever goes wrong inside ``act`` into a
:class:`~robustrl.errors.PolicyRuntimeError` that names the policy, the seat and what it did:

- an exception of any kind, ``SystemExit`` included (only ``KeyboardInterrupt`` and robustrl's own
  errors pass through unchanged); a TorchScript error is cut to its last line, never its trace;
- an output that is not a numeric array (``None``, strings, objects, ragged lists);
- an output of the wrong shape for the N observations given: ``(N, *shape)`` for a Box seat,
  ``(N,)`` integers (or whole-number floats) within range for a Discrete one;
- NaN or infinity, naming the environments (rows) where it appeared.

It sits on the rollout hot path: a type, dtype and shape comparison and one scan of the actions'
exponent bytes (see ``_FAST_FLOATS``) per call; everything else runs only when something is
wrong.
"""

from __future__ import annotations

import sys
from typing import Any, NoReturn

import numpy as np
from gymnasium import spaces

from robustrl.errors import PolicyLoadError, PolicyRuntimeError, RobustRLError
from robustrl.policies.actor import ForwardsHooks

#: Longest exception text quoted in an error message (characters).
_MAX_MESSAGE = 300
_NUMERIC_KINDS = frozenset("iuf")


def describe_exception(exc: BaseException) -> str:
    """``"RuntimeError: boom"``: an exception's type and the one line of its message that matters.

    A TorchScript error carries its interpreter traceback in the message; only its last line
    (the original error, ``builtins.RuntimeError: boom``) is kept. Other messages keep their first
    non-empty line. Long lines are shortened.
    """
    name = type(exc).__name__
    text = str(exc)
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    if "TorchScript" in text and lines:
        last = lines[-1]
        head, sep, rest = last.partition(": ")
        if sep and head.replace(".", "").replace("_", "").isalnum():
            name, message = head.rsplit(".", 1)[-1], rest
        else:
            message = last
    else:
        message = lines[0] if lines else ""
    if len(message) > _MAX_MESSAGE:
        message = message[: _MAX_MESSAGE - 3] + "..."
    return f"{name}: {message}" if message else name


#: Native float32 and float64 (item sizes), whose bytes the guard's finite test reads.
#:
#: The exact test is ``np.isfinite``, but right after a policy's torch forward pass a numpy ufunc
#: runs cache-cold and costs several microseconds, more than the guard's whole budget. For these
#: dtypes the guard looks at the last byte of each element instead (sign and top exponent bits):
#: NaN and infinity have every exponent bit set, so that byte is 0x7f or 0xff. Two ``memchr``
#: scans over a copy of those bytes decide; the rare finite values with the same byte
#: (|x| >= 2**127 in float32, 2**1009 in float64) go on to the exact test.
_FAST_FLOATS: dict[np.dtype, int] = (
    {np.dtype(np.float32): 4, np.dtype(np.float64): 8} if sys.byteorder == "little" else {}
)


def _kind_of(value: Any) -> str:
    """A short phrase for what a policy returned: ``None``, ``str``, ``array of dtype object``."""
    if value is None:
        return "None"
    if isinstance(value, np.ndarray):
        return f"an array of dtype {value.dtype}"
    return type(value).__name__


class GuardedActor(ForwardsHooks):
    """An Actor whose every ``act`` call is checked; PolicyRuntimeError names ``ref`` and ``seat``.

    ``actor`` is the policy's own Actor (kept as :attr:`actor`); ``space`` is the action space of
    ``seat`` in the game it plays. Box outputs are returned as the policy gave them (the game
    casts and clips them); Discrete outputs are returned as int64.
    """

    def __init__(self, actor: Any, ref: str, seat: int, space: spaces.Space) -> None:
        self.actor = actor
        self.ref = ref
        self.seat = seat
        self.space = space
        self._where = f"policy {ref} (seat {seat})"
        self._discrete = isinstance(space, spaces.Discrete)
        self._expected: tuple[int, tuple[int, ...]] = (-1, ())
        if isinstance(space, spaces.Discrete):  # self._discrete
            self._tail: tuple[int, ...] = ()
            self._low = int(space.start)
            self._high = int(space.start) + int(space.n)
        elif isinstance(space, spaces.Box):
            self._tail = tuple(int(d) for d in space.shape)
        else:
            raise PolicyLoadError(f"{self._where}: unsupported action space {space}")

    def __repr__(self) -> str:
        return f"GuardedActor({self.ref!r}, seat={self.seat})"

    def _hook_targets(self) -> list[Any]:
        return [self.actor]

    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """The policy's actions for ``obs`` (N rows), checked; PolicyRuntimeError otherwise."""
        try:
            out = self.actor.act(obs, deterministic=deterministic)
        except (KeyboardInterrupt, RobustRLError):
            raise
        except BaseException as exc:  # SystemExit too: a policy must never end the process
            raise PolicyRuntimeError(
                f"{self._where}: act() raised {describe_exception(exc)}"
            ) from exc
        if type(out) is not np.ndarray:
            out = self._as_array(out)
        n = len(obs)
        expected = self._expected
        if expected[0] != n:  # (N, shape), rebuilt only when the batch size changes
            expected = self._expected = (n, (n, *self._tail))
        dtype = out.dtype
        size = _FAST_FLOATS.get(dtype)
        if size is None and dtype.kind not in _NUMERIC_KINDS:
            self._fail(f"act() returned {_kind_of(out)}; actions must be numbers")
        if out.shape != expected[1]:
            self._fail(
                f"act() on {n} observations returned shape {out.shape}; seat {self.seat} "
                f"takes {expected[1]}"
            )
        if self._discrete:
            return self._discrete_actions(out)
        if size is not None:
            top = out.tobytes()[size - 1 :: size]  # see _FAST_FLOATS
            if (b"\x7f" in top or b"\xff" in top) and not np.isfinite(out).all():
                self._non_finite(out)
        elif dtype.kind == "f" and not np.isfinite(out).all():
            self._non_finite(out)
        return out

    # -- the slow paths, taken only when something is wrong or needs converting ------------------

    def _fail(self, what: str) -> NoReturn:
        raise PolicyRuntimeError(f"{self._where}: {what}")

    def _as_array(self, out: Any) -> np.ndarray:
        if out is None or isinstance(out, (str, bytes)):
            self._fail(f"act() returned {_kind_of(out)}, not an array of actions")
        try:
            array = np.asarray(out)
        except Exception:  # ragged lists, tensors that need grad, objects numpy cannot read
            self._fail(f"act() returned {_kind_of(out)} that is not an array of numbers")
        if array.dtype.kind not in _NUMERIC_KINDS:
            self._fail(
                f"act() returned {_kind_of(out)} of dtype {array.dtype}; actions must be numbers"
            )
        return array

    def _non_finite(self, out: np.ndarray) -> NoReturn:
        rows = ~np.isfinite(out.reshape(out.shape[0], -1)).all(axis=1)
        bad = np.flatnonzero(rows)
        more = f" and {len(bad) - 8} more" if len(bad) > 8 else ""
        self._fail(f"act() returned NaN or infinity in environments {bad[:8].tolist()}{more}")

    def _discrete_actions(self, out: np.ndarray) -> np.ndarray:
        if out.dtype.kind == "f":
            if not np.isfinite(out).all():
                self._non_finite(out)
            if not np.equal(np.round(out), out).all():
                bad = np.flatnonzero(np.round(out) != out)
                self._fail(
                    f"act() returned discrete actions that are not whole numbers in environments "
                    f"{bad[:8].tolist()} (e.g. {out[bad[0]].item()!r})"
                )
        if out.size:
            low, high = out.min(), out.max()
            if low < self._low or high >= self._high:
                bad = np.flatnonzero((out < self._low) | (out >= self._high))
                self._fail(
                    f"act() returned discrete actions outside [{self._low}, {self._high}) in "
                    f"environments {bad[:8].tolist()} (e.g. {out[bad[0]].item()!r})"
                )
        return out.astype(np.int64, copy=False)


def guard(actor: Any, ref: str, seat: int, space: spaces.Space) -> GuardedActor:
    """``actor`` wrapped in a :class:`GuardedActor` (an already guarded one is re-wrapped bare)."""
    inner = actor.actor if isinstance(actor, GuardedActor) else actor
    return GuardedActor(inner, ref, seat, space)
