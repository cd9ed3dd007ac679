"""Mixture policies: a randomized policy that plays one of its members for a whole episode.

A mixture card (``NAME.mixture.json``) names its members and their probabilities; it is what
the PSRO defense ships (the victim side's Nash mixture over its versions, a real, deployable
randomized policy). Every loader plays it: :func:`robustrl.policies.io.load_policy` returns a
:class:`MixtureActor`, which draws a member per environment when an episode starts and plays
it to the episode's end; the loops that play policies tell it where episodes ended
(:func:`episodes_ended`).

The card is data only: members are ``zoo:`` references or ``.safetensors`` files (paths
relative to the card's folder), so loading a mixture never runs code, and a mixture cannot
nest another. The format::

    {"format": "robustrl-mixture/1", "name": "...", "seat": 1,
     "members": [{"policy": "../round-1/victim.safetensors", "weight": 0.25}, ...],
     "training": {...}}
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from robustrl.errors import PolicyLoadError
from robustrl.numbers import finite_float, shown
from robustrl.policies.actor import (
    Actor,
    episodes_ended,
    forget,
    restore_memory,
    save_memory,
)
from robustrl.specs import PolicyRef
from robustrl.storage import write_json

__all__ = ["MixtureActor", "MixtureCard", "episodes_ended", "read_mixture", "write_mixture"]

MIXTURE_FORMAT = "robustrl-mixture/1"
#: The suffix that marks a mixture card among policy references.
MIXTURE_SUFFIX = ".mixture.json"
MAX_MEMBERS = 64
_MAX_BYTES = 1 << 20
_TOLERANCE = 1e-6


@dataclass(frozen=True)
class MixtureCard:
    """A parsed mixture card: member references (resolved) and their probabilities."""

    path: Path
    name: str
    seat: int | None
    members: tuple[str, ...]
    weights: tuple[float, ...]
    training: dict[str, Any] | None = None


def _fail(path: Path, message: str) -> PolicyLoadError:
    return PolicyLoadError(f"{path}: {message}")


def read_mixture(path: Path) -> MixtureCard:
    """Parse and check a mixture card; PolicyLoadError names the file and the field."""
    if not path.is_file():
        raise _fail(path, "mixture card not found")
    if path.stat().st_size > _MAX_BYTES:
        raise _fail(path, f"a mixture card is at most {_MAX_BYTES:,} bytes")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _fail(path, f"not a JSON mixture card ({exc})") from exc
    if not isinstance(data, dict) or data.get("format") != MIXTURE_FORMAT:
        raise _fail(path, f"format: expected {MIXTURE_FORMAT!r}")
    seat = data.get("seat")
    if seat is not None and seat not in (0, 1):
        raise _fail(path, f"seat: expected 0, 1 or null, got {seat!r}")
    members = data.get("members")
    if not isinstance(members, list) or not 1 <= len(members) <= MAX_MEMBERS:
        raise _fail(path, f"members: expected a list of 1 to {MAX_MEMBERS} members")
    refs: list[str] = []
    weights: list[float] = []
    for i, member in enumerate(members):
        where = f"members[{i}]"
        if not isinstance(member, dict) or set(member) != {"policy", "weight"}:
            raise _fail(path, f"{where}: expected {{policy: ..., weight: ...}}")
        ref, weight = member["policy"], member["weight"]
        if not isinstance(ref, str) or not (ref.startswith("zoo:") or ref.endswith(".safetensors")):
            raise _fail(
                path,
                f"{where}.policy: a mixture's members are zoo: references or .safetensors "
                f"files, not {str(ref)[:80]!r}",
            )
        if ref.startswith("zoo:"):
            try:  # the zoo's naming rule, checked here so that the error names this file
                PolicyRef(ref=ref)
            except ValidationError as exc:
                why = exc.errors(include_url=False)[0]["msg"].removeprefix("Value error, ")
                raise _fail(path, f"{where}.policy: {why}") from None
        if isinstance(weight, bool) or not isinstance(weight, (int, float)):
            raise _fail(path, f"{where}.weight: expected a number")
        number = finite_float(weight)
        if number is None or number < 0:
            raise _fail(path, f"{where}.weight: expected a finite number >= 0, got {shown(weight)}")
        refs.append(ref if ref.startswith("zoo:") else str(path.parent / ref))
        weights.append(number)
    total = sum(weights)
    if abs(total - 1.0) > _TOLERANCE:
        raise _fail(path, f"members: the weights sum to {total}, not 1")
    training = data.get("training")
    return MixtureCard(
        path=path,
        name=str(data.get("name", path.stem)),
        seat=seat,
        members=tuple(refs),
        weights=tuple(w / total for w in weights),
        training=training if isinstance(training, dict) else None,
    )


def write_mixture(
    path: Path,
    members: Sequence[Path | str],
    weights: Sequence[float],
    name: str,
    seat: int | None,
    training: dict[str, Any] | None = None,
) -> Path:
    """Write a mixture card at ``path`` (its name must end in ``.mixture.json``); file members
    are written relative to the card's folder. Members of weight 0 are left out."""
    if not str(path).endswith(MIXTURE_SUFFIX):
        raise ValueError(f"a mixture card's name ends in {MIXTURE_SUFFIX}: {path}")
    entries: list[dict[str, Any]] = []
    for member, weight in zip(members, weights, strict=True):
        if weight <= 0:
            continue
        ref = str(member)
        if not ref.startswith("zoo:"):
            ref = _relative(Path(member), path.parent)
        entries.append({"policy": ref, "weight": float(weight)})
    total = sum(e["weight"] for e in entries)
    for entry in entries:
        entry["weight"] /= total
    card = {
        "format": MIXTURE_FORMAT,
        "name": name,
        "seat": seat,
        "members": entries,
        "training": training,
    }
    write_json(path, card)
    return path


def _relative(target: Path, base: Path) -> str:
    """``target`` relative to the folder ``base`` (``..`` where needed)."""
    import os

    return Path(os.path.relpath(target.resolve(), base.resolve())).as_posix()


class MixtureActor:
    """Plays member ``assignment[i]`` in environment i; draws a member when an episode starts.

    It must see every environment of its seat at every step (as a victim, or as an opponent:
    :class:`~robustrl.rl.opponents.OpponentPool` hands it every environment): a call
    with another number of environments than the last is a new game, and every environment
    draws anew. :meth:`episodes_ended` draws new members for the environments whose episode
    ended. ``seed`` seeds the draws (one stream until :meth:`reseed`, which a trainer calls
    where it resets the game: a job that plays the same matches in the same order draws the
    same members, and a resumed one too). A match played between training steps draws its own
    members (:func:`~robustrl.policies.actor.own_memory`).
    """

    #: Keeps per-episode state: it must see whole batches, and be told where episodes end.
    per_episode = True

    def __init__(
        self, members: Sequence[Actor], weights: Sequence[float], name: str, seed: int = 0
    ) -> None:
        if len(members) != len(weights) or not members:
            raise ValueError("a mixture needs one weight per member, and at least one member")
        self.members = list(members)
        self.weights = np.asarray(weights, dtype=np.float64)
        self.weights = self.weights / self.weights.sum()
        self.name = name
        self.rng = np.random.default_rng(seed)
        self.assignment: np.ndarray | None = None

    def _draw(self, k: int) -> np.ndarray:
        return self.rng.choice(len(self.members), size=k, p=self.weights)

    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Every environment's action from its current member."""
        n = len(obs)
        if self.assignment is None or len(self.assignment) != n:
            self.assignment = self._draw(n)  # a new game
        out: np.ndarray | None = None
        for index in np.unique(self.assignment):
            rows = np.flatnonzero(self.assignment == index)
            actions = np.asarray(self.members[int(index)].act(obs[rows], deterministic))
            if out is None:
                out = np.zeros((n, *actions.shape[1:]), dtype=actions.dtype)
            out[rows] = actions
        assert out is not None
        return out

    def forget(self) -> None:
        """The game was reset: the members forget (recurrent ones); the draws stay as they are."""
        for member in self.members:
            forget(member)

    def reseed(self, seed: int) -> None:
        """Restart the draws from ``seed``: every environment draws its member afresh at the
        next step (a trainer resets the game here, so every episode is new)."""
        self.rng = np.random.default_rng(seed)
        self.assignment = None

    def save_memory(self) -> tuple[list[Any], np.ndarray | None]:
        """The game in progress, put aside: the members' memories and every environment's
        draw. The draws are taken, so a match played before :meth:`restore_memory` draws its
        members afresh; it must: the members of episodes in progress are not drawn with the
        weights (long episodes are more often in progress than short ones)."""
        saved = ([save_memory(member) for member in self.members], self.assignment)
        self.assignment = None
        return saved

    def restore_memory(self, memory: tuple[list[Any], np.ndarray | None]) -> None:
        """Give back what :meth:`save_memory` took: the game in progress goes on with the same
        member in every environment."""
        members, self.assignment = memory
        for member, saved in zip(self.members, members, strict=True):
            restore_memory(member, saved)

    def episodes_ended(self, done: np.ndarray) -> None:
        """Draw new members for the environments whose episode just ended."""
        if self.assignment is None:
            return
        done = np.asarray(done, dtype=bool)
        k = int(done.sum())
        if k:
            self.assignment[done] = self._draw(k)
