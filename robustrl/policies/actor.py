"""The one interface every policy offers to games and evaluations: batched ``act``."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch

from robustrl.games.scripted import ScriptedPlayer
from robustrl.policies.actor_critic import ActorCritic


@runtime_checkable
class Actor(Protocol):
    """Maps a batch of observations (N, obs_dim) to a batch of actions."""

    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Actions for a batch of observations."""
        ...


class TorchActor:
    """An Actor over a torch module: an :class:`ActorCritic` or a TorchScript function.

    ``module`` is kept for whitebox use only; black-box attackers receive ``act`` alone.

    Any other module is called as ``module(obs)`` with the observations as a float32 tensor
    (N, D), plus, where its ``forward`` takes them (see :func:`call_arguments`), the keyword
    ``deterministic`` (bool) and ``action_mask`` (float32 (N, n), the rows of ``mask_slice``:
    1 legal, 0 illegal, an all-zero row for the seat not to move). ``index`` reorders the
    observations first (an observation convention, :mod:`robustrl.policies.conventions`).
    """

    def __init__(
        self,
        module: torch.nn.Module,
        discrete: bool = False,
        *,
        takes: frozenset[str] = frozenset(),
        mask_slice: slice | None = None,
        index: tuple[int, ...] | None = None,
    ) -> None:
        self.module = module.eval()
        self.discrete = discrete
        self.takes = takes
        self.mask_slice = mask_slice
        self.index = None if index is None else torch.as_tensor(index, dtype=torch.long)

    def call(self, x: torch.Tensor, deterministic: bool) -> object:
        """The module's output for observations ``x`` (robustrl's layout), as its contract
        asks to be called (a module that is not an ActorCritic)."""
        kwargs: dict[str, object] = {}
        if "deterministic" in self.takes:
            kwargs["deterministic"] = bool(deterministic)
        if "action_mask" in self.takes and self.mask_slice is not None:
            kwargs["action_mask"] = x[:, self.mask_slice]
        if self.index is not None:
            x = x.index_select(-1, self.index)
        return self.module(x, **kwargs)

    @torch.inference_mode()
    def act(self, obs: np.ndarray, deterministic: bool = True) -> Any:
        """Actions: float32, or int64 when discrete (floats if a module returns floats); what
        a module returns that is no tensor comes back as it is, for the guard to report."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        # An ActorCritic's actions are a fresh tensor, so its memory can be handed out as it is;
        # any other module might return a tensor it keeps (and changes later): copy that.
        network = self.module if isinstance(self.module, ActorCritic) else None
        fresh = network is not None
        action: object
        if network is not None and deterministic:
            action = network.mean_action(x)  # no distribution, no log-probability
        elif network is not None:
            action, _ = network.sample(x)
        else:
            action = self.call(x, deterministic)
        if not isinstance(action, torch.Tensor):
            return action  # not actions at all: the guard (policies/guard.py) says what came back
        out = action.numpy()
        if out.dtype.kind not in "iuf":
            return out.copy()  # bool, complex: refused by the guard rather than cast silently
        if self.discrete:
            # Floats stay floats so that NaN is reported, not cast to a garbage integer; the
            # guard checks that they are whole numbers and casts them.
            return out.astype(np.int64 if out.dtype.kind in "iu" else out.dtype, copy=not fresh)
        return out.astype(np.float32, copy=not fresh)


class ScriptedActor:
    """An Actor over a scripted player; ``deterministic`` does not change what it does."""

    def __init__(self, player: ScriptedPlayer) -> None:
        self.player = player

    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """The scripted player's actions."""
        return self.player.act(obs)

    def reseed(self, seed: int) -> None:
        """Forwarded to the player where it draws at random (random, minimax's tie-breaks)."""
        reseed(self.player, seed)


#: The optional arguments a policy module's ``forward`` (or a ``python:`` policy's ``act``) may
#: take, by name.
CONTRACT_ARGUMENTS = ("deterministic", "action_mask")


def call_arguments(fn: object) -> frozenset[str]:
    """Which of :data:`CONTRACT_ARGUMENTS` a callable takes: a TorchScript method (read from its
    schema) or a Python function (from its signature, ``**kwargs`` taking them all)."""
    schema = getattr(fn, "schema", None)
    names: set[str] = set()
    if schema is not None and hasattr(schema, "arguments"):
        names = {arg.name for arg in schema.arguments}
    else:
        import inspect

        try:
            parameters = inspect.signature(fn).parameters.values()  # type: ignore[arg-type]
        except (TypeError, ValueError):
            return frozenset()
        for p in parameters:
            if p.kind is inspect.Parameter.VAR_KEYWORD:
                return frozenset(CONTRACT_ARGUMENTS)
            names.add(p.name)
    return frozenset(name for name in CONTRACT_ARGUMENTS if name in names)


@contextmanager
def own_memory(*actors: Any) -> Iterator[None]:
    """Play a game of its own with ``actors`` inside the block: a recurrent policy's memory of
    the game it was playing is put aside, the block starts from an empty memory, and the memory
    is given back at the end, so a match between two training steps (a learning curve's
    evaluation, with the very victim the trainer plays) leaves the training episodes' memories
    as they were. A mixture puts its draws aside the same way and draws afresh in the block.
    Other actors have nothing to put aside."""
    saved = [save_memory(actor) for actor in actors]
    for actor in actors:
        forget(actor)
    try:
        yield
    finally:
        # Last in, first out: where one actor is given twice (a policy against itself, or two
        # wrappers of one mixture), the first save holds the game in progress and the later
        # ones an empty one, so the first is given back last.
        for actor, memory in reversed(list(zip(actors, saved, strict=True))):
            restore_memory(actor, memory)


def save_memory(actor: Any) -> Any:
    """What ``actor`` remembers of the game it plays, put aside for :func:`restore_memory`: a
    recurrent policy's memory (a copy), a mixture's draws (taken: the mixture draws afresh for
    the next game), possibly wrapped; None for the others."""
    hook = getattr(actor, "save_memory", None)
    return hook() if hook is not None else None


def restore_memory(actor: Any, memory: Any) -> None:
    """Give ``actor`` back what :func:`save_memory` took."""
    hook = getattr(actor, "restore_memory", None)
    if hook is not None:
        hook(memory)


def forget(actor: Any) -> None:
    """Tell ``actor`` that the game was reset, so every environment starts a new episode: a
    recurrent policy (:class:`~robustrl.policies.recurrent.RecurrentActor`, possibly wrapped or
    in a mixture) zeroes its memory; others ignore it. (A mixture keeps its draws: its
    members' streams stay as they were.)"""
    hook = getattr(actor, "forget", None)
    if hook is not None:
        hook()


def reseed(actor: Any, seed: int) -> None:
    """Restart ``actor``'s own random draws from ``seed`` where it keeps any (a
    :class:`~robustrl.policies.mixture.MixtureActor`, possibly wrapped, which then draws every
    environment's member afresh; a random or minimax scripted player); others ignore it. A
    trainer calls it where it resets the game, so a resumed run draws what an uninterrupted one
    draws."""
    hook = getattr(actor, "reseed", None)
    if hook is not None:
        hook(seed)


def reseed_each(actors: Sequence[Any], seed: int) -> None:
    """:func:`reseed` each of ``actors`` from its own seed, derived from ``seed`` and its place
    in ``actors``."""
    children = np.random.SeedSequence(seed).spawn(len(actors))
    for actor, child in zip(actors, children, strict=True):
        reseed(actor, int(child.generate_state(1)[0]))


class ForwardsHooks:
    """The trainer's optional hooks (``per_episode``, :func:`episodes_ended`, :func:`forget`,
    :func:`reseed`, :func:`save_memory`, :func:`restore_memory`) passed on to the actors a
    wrapper plays through (:meth:`_hook_targets`), so that a mixture or a recurrent policy
    behind the wrapper is told what it needs. ``reseed`` gives every target the seed it gets;
    a wrapper over several independent players overrides it (:func:`reseed_each`)."""

    def _hook_targets(self) -> list[Any]:
        raise NotImplementedError

    @property
    def per_episode(self) -> bool:
        """Whether a target keeps per-episode state (a mixture, a recurrent policy)."""
        return any(getattr(target, "per_episode", False) for target in self._hook_targets())

    def episodes_ended(self, done: np.ndarray) -> None:
        """Forwarded (a mixture draws its next member, a recurrent policy zeroes a memory)."""
        for target in self._hook_targets():
            episodes_ended(target, done)

    def forget(self) -> None:
        """Forwarded (the game was reset: a recurrent policy zeroes its memory)."""
        for target in self._hook_targets():
            forget(target)

    def reseed(self, seed: int) -> None:
        """Forwarded (a mixture or a random player restarts its draws)."""
        for target in self._hook_targets():
            reseed(target, seed)

    def save_memory(self) -> list[Any]:
        """The targets' memories of the game in progress, put aside."""
        return [save_memory(target) for target in self._hook_targets()]

    def restore_memory(self, memory: list[Any]) -> None:
        """Give back what :meth:`save_memory` took."""
        for target, saved in zip(self._hook_targets(), memory, strict=True):
            restore_memory(target, saved)


def episodes_ended(actor: Any, done: np.ndarray) -> None:
    """Tell ``actor`` which environments' episodes just ended, if it keeps per-episode state
    (a :class:`~robustrl.policies.mixture.MixtureActor`, possibly wrapped); others ignore it."""
    hook = getattr(actor, "episodes_ended", None)
    if hook is not None:
        hook(done)
