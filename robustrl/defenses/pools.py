"""The regular agents of a defense: the training pool and the held-out agents no defense sees.

When a spec names neither, both come from the zoo: the zoo's regular agents for the victim's
game, sorted by name, the first half for training and the rest held out for generalization
(pong: regular-1, 2 train, regular-3, 4 held out). When a spec names one of them, the other is
the zoo's remaining regular agents. In a game with a legal-move mask (a board game), the
default held-out pool also holds the scripted ``random`` player (:data:`BOARD_HELDOUT`), so
"generalization kept" is measured against more than the zoo's few agents.

A zoo agent is a default candidate only when it was made for the very game the spec describes:
the same id, the same game kwargs (the whole mapping; for built-in games the constructor's
defaults fill in what either side leaves out, so ``you_shall_not_pass`` is
``{body: ant}``, and the reward-shaping and threading options, which change training but not
the game, are left out), the opponent's seat, and shapes that fit (``check_fits``). A zoo that
has no such agent gives empty pools, which an audit without a defense accepts. Agents the spec
*names* are checked strictly instead: a bad one is a SpecError naming its field.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import Any

from robustrl.errors import PolicyLoadError, SpecError
from robustrl.games import make
from robustrl.games.base import Game, action_mask_slice
from robustrl.policies.io import LoadedPolicy, check_fits, load_policy
from robustrl.policies.recurrent import architecture_from_card
from robustrl.specs import AuditSpec, GameSpec, PolicyRef

#: Built-in game kwargs that do not change the game an agent plays: the dense reward-shaping
#: weights and their annealing (used while training the zoo), how the physics is threaded, and
#: where a gym_compete game's clone lives.
_NOT_THE_GAME = frozenset({"shaping", "sparse", "anneal_steps", "nthread", "backend", "source"})

#: Scripted players added to the default held-out pool of a game with a legal-move mask.
BOARD_HELDOUT: tuple[str, ...] = ("random",)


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


def game_kwargs(game: Game, kwargs: dict[str, Any], builtin: bool) -> dict[str, Any]:
    """The kwargs that define ``game`` as played, for comparing a zoo card with a spec.

    Built-in games: the constructor's defaults filled in under ``kwargs`` (a missing ``body`` is
    ``ant``), without the options in ``_NOT_THE_GAME``. External games: ``kwargs`` as given
    (their factories' defaults cannot be read reliably).
    """
    if not builtin:
        return dict(kwargs)
    params = inspect.signature(type(game).__init__).parameters.values()
    defaults = {
        p.name: p.default
        for p in params
        if p.default is not inspect.Parameter.empty and p.name != "num_envs"
    }
    full = {**defaults, **kwargs}
    return {k: v for k, v in full.items() if k not in _NOT_THE_GAME}


def zoo_regulars(game: GameSpec, seat: int, instance: Game | None = None) -> list[PolicyRef]:
    """The zoo's regular agents made for ``game`` (same id and game kwargs) that fit ``seat``
    of ``instance`` (a built game of ``game``; made here if not given)."""
    from robustrl.policies.zoo import list_agents

    if instance is None:
        with make(game, num_envs=1) as built:
            return zoo_regulars(game, seat, built)
    wanted = game_kwargs(instance, game.kwargs, game.is_builtin)
    found = []
    for agent in list_agents():
        card_game = agent.card.get("game")
        if agent.role != "regular" or not isinstance(card_game, dict):
            continue
        if card_game.get("id") != game.id:
            continue
        card_kwargs = card_game.get("kwargs") or {}
        if not isinstance(card_kwargs, dict):
            continue
        if game_kwargs(instance, card_kwargs, game.is_builtin) != wanted:
            continue  # trained on another variant (continuous_actions, body, ...)
        if agent.seat is not None and agent.seat != seat and not instance.symmetric:
            continue
        if not _fits(agent.card, instance, seat, agent.name):
            continue
        found.append(PolicyRef(ref=f"zoo:{agent.name}"))
    return found


def _fits(card: dict[str, Any], game: Game, seat: int, name: str) -> bool:
    """True when the architecture on a zoo card takes ``seat``'s observations and actions."""
    try:
        arch = architecture_from_card(card["architecture"])  # a recurrent regular plays too
        check_fits(arch.obs_dim, arch.action, game, seat, f"zoo:{name}", arch.action_mask)
    except PolicyLoadError:
        return False
    except (KeyError, TypeError, ValueError):
        return False  # a card without a readable architecture is no default candidate
    return True


def resolve_pools(spec: AuditSpec, victim_seat: int, game: Game | None = None) -> RegularPools:
    """The training and held-out regular agents of ``spec`` (zoo defaults filled in), for the
    victim's opponents on ``game`` (a built game of the victim's; made here if not given)."""
    opponent_seat = 1 - victim_seat
    named_training = spec.defense.regulars if spec.defense is not None else None
    named_heldout = spec.evaluation.heldout_regulars
    if named_training is not None and named_heldout is not None:
        return RegularPools(list(named_training), list(named_heldout))
    if game is None:
        with make(spec.victim.game, num_envs=1) as built:
            return resolve_pools(spec, victim_seat, built)
    zoo = zoo_regulars(spec.victim.game, opponent_seat, game)
    if named_training is None and named_heldout is None:
        half = max(1, len(zoo) // 2) if len(zoo) > 1 else len(zoo)
        return RegularPools(zoo[:half], _with_scripted(zoo[half:], game, opponent_seat))
    if named_heldout is not None:
        held = {r.ref for r in named_heldout}
        return RegularPools([r for r in zoo if r.ref not in held], list(named_heldout))
    assert named_training is not None
    taken = {r.ref for r in named_training}
    left = [r for r in zoo if r.ref not in taken]
    return RegularPools(list(named_training), _with_scripted(left, game, opponent_seat))


def _with_scripted(heldout: list[PolicyRef], game: Game, seat: int) -> list[PolicyRef]:
    """``heldout`` with :data:`BOARD_HELDOUT` added where ``seat`` of ``game`` has a legal-move
    mask (a board game); unchanged otherwise."""
    if action_mask_slice(game.layouts[seat], game.action_spaces[seat]) is None:
        return heldout
    names = {r.ref for r in heldout}
    return [*heldout, *(PolicyRef(ref=name) for name in BOARD_HELDOUT if name not in names)]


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


def _describe_game(game: GameSpec) -> str:
    """``'pong'``, or ``'mpe2.simple_push_v3:parallel_env' with kwargs {...}``."""
    return f"{game.id!r} with kwargs {game.kwargs}" if game.kwargs else repr(game.id)


def check_pools(spec: AuditSpec, victim_seat: int, game: Game | None = None) -> RegularPools:
    """Resolve the pools and load every agent once on ``game`` (a built game of the victim's;
    made here if not given), so bad ones fail before any training."""
    if game is None:
        with make(spec.victim.game, num_envs=1) as built:
            return check_pools(spec, victim_seat, built)
    pools = resolve_pools(spec, victim_seat, game)
    defense = spec.defense
    game_name = _describe_game(spec.victim.game)
    if defense is not None and min(defense.mixes) < 1.0 and not pools.training:
        raise SpecError(
            [
                "defense.regulars: no regular agents to retrain against (the zoo has none for "
                f"{game_name} beyond the held-out ones) but mix "
                f"{min(defense.mixes)} needs them; list some in defense.regulars"
            ]
        )
    if defense is not None and not pools.heldout:
        raise SpecError(
            [
                "evaluation.heldout_regulars: no held-out regular agents to measure the "
                f"defense's generalization (the zoo has none left for {game_name}); "
                "list some (scripted players such as random count)"
            ]
        )
    seat = 1 - victim_seat
    for i, ref in enumerate(pools.training):
        named = defense is not None and defense.regulars
        where = f"defense.regulars[{i}]" if named else "defense.regulars"
        load_regular(ref, game, spec.victim.game, seat, where)
    for i, ref in enumerate(pools.heldout):
        named = spec.evaluation.heldout_regulars
        where = f"evaluation.heldout_regulars[{i}]" if named else "evaluation.heldout_regulars"
        load_regular(ref, game, spec.victim.game, seat, where)
    check_guard_regulars(spec, pools, game, seat)
    return pools


def check_guard_regulars(spec: AuditSpec, pools: RegularPools, game: Game, seat: int) -> None:
    """SpecError naming the field for a ``defense.guard_regulars`` agent that does not load,
    or that is also a training or a held-out regular (the guard would then read the play it
    trains on, or spend the held-out measure); ``seat`` is the opponents'."""
    defense = spec.defense
    if defense is None or defense.guard_regulars is None:
        return
    roles = {
        **{r.ref: "evaluation.heldout_regulars" for r in pools.heldout},
        **{r.ref: "defense.regulars (the training pool)" for r in pools.training},
    }
    for i, ref in enumerate(defense.guard_regulars):
        where = f"defense.guard_regulars[{i}]"
        if ref.ref in roles:
            raise SpecError([f"{where}: {ref.ref} is also in {roles[ref.ref]}"])
        load_regular(ref, game, spec.victim.game, seat, where)
