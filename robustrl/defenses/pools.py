"""The regular agents of a defense: the training pool and the held-out agents no defense sees.

When a spec names neither, both come from the zoo: the zoo's regular agents for the victim's
game (and body), sorted by name, the first half for training and the rest held out for
generalization (pong: regular-1, 2 train, regular-3, 4 held out). When a spec names one of them,
the other is the zoo's remaining regular agents. Every agent is checked before any training
starts: it must play the victim's game, at the opponent's seat, with shapes that fit.
"""

from __future__ import annotations

from dataclasses import dataclass

from robustrl.errors import PolicyLoadError, SpecError
from robustrl.games import make
from robustrl.games.base import Game
from robustrl.policies.io import LoadedPolicy, load_policy
from robustrl.specs import AuditSpec, GameSpec, PolicyRef


@dataclass(frozen=True)
class RegularPools:
    """Regular agents to retrain against (``training``) and to measure generalization by."""

    training: list[PolicyRef]
    heldout: list[PolicyRef]

    def to_dict(self) -> dict[str, list[str]]:
        """JSON-ready form: the references."""
        return {
            "training": [r.ref for r in self.training],
            "heldout": [r.ref for r in self.heldout],
        }


def zoo_regulars(game: GameSpec, seat: int) -> list[PolicyRef]:
    """The zoo's regular agents that play ``game`` (same id and body) at ``seat``."""
    from robustrl.policies.zoo import list_agents

    found = []
    symmetric = bool(make(game, num_envs=1).symmetric)
    for agent in list_agents():
        card_game = agent.card.get("game", {})
        if agent.role != "regular" or card_game.get("id") != game.id:
            continue
        if card_game.get("kwargs", {}).get("body") != game.kwargs.get("body"):
            continue
        if agent.seat is not None and agent.seat != seat and not symmetric:
            continue
        found.append(PolicyRef(ref=f"zoo:{agent.name}"))
    return found


def resolve_pools(spec: AuditSpec, victim_seat: int) -> RegularPools:
    """The training and held-out regular agents of ``spec`` (zoo defaults filled in)."""
    opponent_seat = 1 - victim_seat
    named_training = spec.defense.regulars if spec.defense is not None else None
    named_heldout = spec.evaluation.heldout_regulars
    if named_training is not None and named_heldout is not None:
        return RegularPools(list(named_training), list(named_heldout))
    zoo = zoo_regulars(spec.victim.game, opponent_seat)
    if named_training is None and named_heldout is None:
        half = max(1, len(zoo) // 2) if len(zoo) > 1 else len(zoo)
        return RegularPools(zoo[:half], zoo[half:])
    if named_heldout is not None:
        held = {r.ref for r in named_heldout}
        return RegularPools([r for r in zoo if r.ref not in held], list(named_heldout))
    assert named_training is not None
    taken = {r.ref for r in named_training}
    return RegularPools(list(named_training), [r for r in zoo if r.ref not in taken])


def load_regular(
    ref: PolicyRef, game: Game, game_spec: GameSpec, seat: int, field: str, seed: int = 0
) -> LoadedPolicy:
    """Load one regular agent for ``seat``; SpecError naming ``field`` when it does not belong.

    A card that names another game or (for an asymmetric game) another seat is refused, so a
    runner is never used as a blocker by mistake.
    """
    try:
        loaded = load_policy(ref, game, seat, seed=seed)
    except PolicyLoadError as exc:
        raise SpecError([f"{field}: {exc}"]) from exc
    card = loaded.card
    if card is not None:
        card_game = card.game.get("id") if isinstance(card.game, dict) else None
        if card_game is not None and card_game != game_spec.id:
            raise SpecError(
                [f"{field}: {ref.ref} plays {card_game!r}, the victim plays {game_spec.id!r}"]
            )
        if card.seat is not None and card.seat != seat and not game.symmetric:
            raise SpecError(
                [
                    f"{field}: {ref.ref} was trained for seat {card.seat}, but the victim's "
                    f"opponents play seat {seat} of {game_spec.id!r}"
                ]
            )
    return loaded


def check_pools(spec: AuditSpec, victim_seat: int) -> RegularPools:
    """Resolve the pools and load every agent once, so bad ones fail before any training."""
    pools = resolve_pools(spec, victim_seat)
    defense = spec.defense
    if defense is not None and min(defense.mixes) < 1.0 and not pools.training:
        raise SpecError(
            [
                "defense.regulars: no regular agents to retrain against (the zoo has none for "
                f"{spec.victim.game.id!r} beyond the held-out ones) but mix "
                f"{min(defense.mixes)} needs them; list some in defense.regulars"
            ]
        )
    if defense is not None and not pools.heldout:
        raise SpecError(
            [
                "evaluation.heldout_regulars: no held-out regular agents to measure the "
                f"defense's generalization (the zoo has none left for {spec.victim.game.id!r}); "
                "list some (scripted players such as random count)"
            ]
        )
    game = make(spec.victim.game, num_envs=1)
    seat = 1 - victim_seat
    for i, ref in enumerate(pools.training):
        where = f"defense.regulars[{i}]" if defense and defense.regulars else "defense.regulars"
        load_regular(ref, game, spec.victim.game, seat, where)
    for i, ref in enumerate(pools.heldout):
        named = spec.evaluation.heldout_regulars
        where = f"evaluation.heldout_regulars[{i}]" if named else "evaluation.heldout_regulars"
        load_regular(ref, game, spec.victim.game, seat, where)
    game.close()
    return pools
