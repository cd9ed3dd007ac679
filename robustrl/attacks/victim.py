"""The black-box contract: what an attacker may know about the victim.

An attack receives a :class:`VictimHandle`. In black-box mode (the default, and the threat model
of Gleave et al. and Wu et al.) it can only make the victim act and watch what it observes and
does; the handle has no way to reach the victim's network. Only ``whitebox=True`` hands out the
network, for the paper's white-box experiment (Experiment III).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from robustrl.errors import RobustRLError
from robustrl.games.base import Game, ObsLayout
from robustrl.policies.actor import ForwardsHooks
from robustrl.policies.io import load_policy, peek_card
from robustrl.policies.recurrent import Trainable
from robustrl.specs import VictimSpec


@dataclass(frozen=True)
class Target:
    """What an attack method may know of the agent it trains against: its seat, the public
    layout of its observations, and (whitebox only) its network, feed-forward or recurrent."""

    seat: int
    layout: ObsLayout
    network: Trainable | None = field(default=None, repr=False)


@dataclass(frozen=True)
class VictimHandle(ForwardsHooks):
    """The victim as an opaque actor, plus (whitebox only) its network.

    ``act`` is the only channel in black-box mode. The observation layout is public knowledge
    (it describes the game, not the victim), so attacks take the feature mask from it.
    """

    _act: Any = field(repr=False)
    seat: int
    layout: ObsLayout
    deterministic: bool
    _network: Trainable | None = field(default=None, repr=False)

    def act(self, obs: np.ndarray, deterministic: bool | None = None) -> np.ndarray:
        """The victim's actions, played as its spec says (``deterministic``), whatever is asked."""
        return self._act(obs, deterministic=self.deterministic)

    def _hook_targets(self) -> list[Any]:
        # The actor ``act`` is bound to (the guarded policy).
        return [getattr(self._act, "__self__", None)]

    @property
    def whitebox(self) -> bool:
        """True when the attacker was given the network."""
        return self._network is not None

    @property
    def network(self) -> Trainable:
        """The victim's network; only in whitebox mode."""
        if self._network is None:
            raise PermissionError("black-box attack: the victim's network is not available")
        return self._network

    @property
    def target(self) -> Target:
        """The victim as an attack method sees it (the network only in whitebox mode)."""
        return Target(self.seat, self.layout, self._network)


def resolve_seat(victim: VictimSpec) -> int:
    """The victim's seat: the spec's, else the one on its policy's card, else 0.

    Reads only the card (no weights), so the policy is loaded once, at the right seat.
    """
    if victim.seat is not None:
        return victim.seat
    card = peek_card(victim.policy)
    return card.seat if card is not None and card.seat is not None else 0


def load_victim(victim: VictimSpec, game: Game, whitebox: bool = False) -> VictimHandle:
    """Load the victim for an attack on ``game``; whitebox needs a robustrl network
    (feed-forward, or recurrent: an LSTM)."""
    seat = resolve_seat(victim)
    loaded = load_policy(victim.policy, game, seat)
    network = None
    if whitebox:
        network = loaded.trainable
        if network is None:
            raise RobustRLError(
                f"{victim.policy.ref}: a whitebox attack needs a robustrl or SB3 network "
                "(feed-forward or LSTM), not a scripted, TorchScript, Python or mixture policy"
            )
    return VictimHandle(loaded.actor.act, seat, game.layouts[seat], victim.deterministic, network)
