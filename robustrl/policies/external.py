"""TorchScript and ``python:`` policies: how robustrl calls them (the contract).

A **TorchScript** file (``PATH.pt``) or a ``python:module:callable`` that returns a
``torch.nn.Module`` is called as::

    forward(obs: Tensor, deterministic: bool = True, action_mask: Optional[Tensor] = None) -> Tensor

- ``obs``: float32, shape (N, D): N environments, D the seat's observation features in
  robustrl's layout (or in the convention the policy reference names with ``observation:``,
  see :mod:`robustrl.policies.conventions`).
- ``deterministic`` (optional argument): passed when ``forward`` takes it; True asks for the
  policy's most likely action, False for a sample (``victim.deterministic: false``,
  ``--stochastic``). A module without it is called with ``obs`` alone and plays whatever it
  plays (``robustrl validate`` warns when that makes every game of a game without chance the
  same).
- ``action_mask`` (optional argument): passed when ``forward`` takes it and the game has a mask:
  float32 (N, n), 1 for a legal move and 0 for an illegal one. The seat that is not to move gets
  an **all-zero** row (its action is ignored): a masked softmax over such a row is NaN, so treat
  an all-zero row as "anything". The same mask is also inside ``obs`` (the layout's
  ``action_mask`` slice) for policies that read it there.
- returns a tensor of actions: shape (N,) of integers (or whole-number floats) for a Discrete
  seat, (N, *shape) floats for a Box seat. Anything else is refused at load (a probe on zeros)
  or at play (:mod:`robustrl.policies.guard`), naming the policy.

A ``python:`` callable may instead return an object with ``act(obs, deterministic=True)``
taking a float32 NumPy array (N, D) and returning a NumPy array of actions as above; it gets
``action_mask=`` too when ``act`` takes it. The callable is called with no arguments. A module
beside the spec file is found without ``PYTHONPATH`` (the spec's folder is searched first).
Python policies run their own code: they need ``trust: true``.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch
from gymnasium import spaces

from robustrl.errors import PolicyLoadError, RobustRLError
from robustrl.games.base import Game, action_mask_slice
from robustrl.policies.actor import ForwardsHooks, TorchActor, call_arguments
from robustrl.policies.conventions import native_index, resolve_index
from robustrl.policies.guard import describe_exception
from robustrl.specs import PolicyRef


def convention_index(ref: PolicyRef, game: Game, seat: int) -> tuple[int, ...] | None:
    """The input index a TorchScript or python: policy's ``observation:`` asks for (None:
    robustrl's layout, which ``auto`` means for them)."""
    convention = ref.observation
    if convention in ("auto", "robustrl"):
        return None
    dim = len(native_index(game, seat)) if convention == "pettingzoo" else len(convention)
    return resolve_index(convention, game, seat, dim, ref.ref)


def _mask(game: Game, seat: int) -> slice | None:
    return action_mask_slice(game.layouts[seat], game.action_spaces[seat])


def module_actor(module: torch.nn.Module, game: Game, seat: int, ref: PolicyRef) -> TorchActor:
    """A TorchActor calling ``module`` by the contract, probed on zeros to check its output."""
    forward = getattr(module, "forward", module)
    actor = TorchActor(
        module,
        isinstance(game.action_spaces[seat], spaces.Discrete),
        takes=call_arguments(forward),
        mask_slice=_mask(game, seat),
        index=convention_index(ref, game, seat),
    )
    _probe(actor, game, seat, ref.ref)
    return actor


def _probe(actor: TorchActor, game: Game, seat: int, source: str) -> None:
    """Run the module on zeros to check its output's shape; PolicyLoadError otherwise."""
    obs = torch.zeros((2, *game.observation_spaces[seat].shape))
    try:
        with torch.inference_mode():
            out = actor.call(obs, True)
    except (KeyboardInterrupt, RobustRLError):
        raise
    except BaseException as exc:  # SystemExit too: loading a policy must not end the process
        raise PolicyLoadError(
            f"{source}: the policy fails on this game's observations ({describe_exception(exc)})"
        ) from exc
    if not isinstance(out, torch.Tensor):
        raise PolicyLoadError(
            f"{source}: the policy must return a tensor of actions, got {type(out).__name__} "
            "(the contract: docs/guide/bring-your-own-agent.md)"
        )
    space = game.action_spaces[seat]
    if isinstance(space, spaces.Discrete):
        if tuple(out.shape) != (2,):
            raise PolicyLoadError(
                f"{source}: a discrete policy must return (N,) actions, got {tuple(out.shape)}"
            )
        return
    assert space.shape is not None  # a game's other action spaces are Boxes, which have shapes
    if tuple(out.shape) != (2, *space.shape):
        raise PolicyLoadError(
            f"{source}: the policy returns actions of shape {tuple(out.shape[1:])}, "
            f"seat {seat} of {game.id!r} takes {space.shape}"
        )


class PythonActor(ForwardsHooks):
    """A ``python:`` policy's ``act`` called by the contract (index, deterministic, mask).

    The trainer's hooks reach the policy where it defines them (all optional): ``reseed(seed)``
    where the game is reset and every stream restarts (so a resumed run draws what an
    uninterrupted one does), ``per_episode = True`` with ``episodes_ended(done)`` and
    ``forget()`` for per-episode state, and ``save_memory()`` / ``restore_memory(memory)`` for
    a match played between training steps."""

    def __init__(self, policy: Any, game: Game, seat: int, ref: PolicyRef) -> None:
        self.policy = policy
        self.takes = call_arguments(policy.act)
        self.mask_slice = _mask(game, seat)
        index = convention_index(ref, game, seat)
        self.index = None if index is None else np.asarray(index, dtype=np.int64)

    def act(self, obs: np.ndarray, deterministic: bool = True) -> Any:
        """The policy's actions for ``obs`` (robustrl's layout)."""
        x = np.asarray(obs, dtype=np.float32)
        kwargs: dict[str, Any] = {}
        if "deterministic" in self.takes:
            kwargs["deterministic"] = bool(deterministic)
        if "action_mask" in self.takes and self.mask_slice is not None:
            kwargs["action_mask"] = x[:, self.mask_slice]
        if self.index is not None:
            x = x[:, self.index]
        return self.policy.act(x, **kwargs)

    def _hook_targets(self) -> list[Any]:
        return [self.policy]


@contextlib.contextmanager
def search_path(folder: str | None) -> Iterator[None]:
    """``folder`` first on ``sys.path`` while a ``python:`` policy's module is imported."""
    if folder is None:
        yield
        return
    sys.path.insert(0, folder)
    try:
        yield
    finally:
        with contextlib.suppress(ValueError):
            sys.path.remove(folder)
