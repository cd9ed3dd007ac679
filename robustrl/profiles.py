"""Budget profiles: defaults that a spec file's own values always override.

``quick`` is the models' own defaults, sized for minutes on a laptop: when the file names no
attacks, the audit runs :data:`~robustrl.specs.DEFAULT_ATTACK_METHODS`. ``paper`` uses the
budgets of Wu et al. 2021 (Section 6): 8 seeds, 4M timesteps on pong and 20M on the MuJoCo
games; when the file names no attacks, it runs the whole portfolio, every method of
:data:`~robustrl.specs.PORTFOLIO_METHODS` with its default settings, all on the same seeds and
budget so that each is paired with the baseline. A file's own ``attacks:`` list is kept as it is.
Its defense is the population defense (``method: population``, :data:`PAPER_DEFENSE`): rounds
of PFSP-weighted hardening against a growing population of fresh re-attacks, each round guarded
by ``retain_target``, beside the same mix grid (mix 0.0 is the regulars-only control).

On a turn-based board game (PettingZoo's classic games), ``quick`` is :data:`BOARD_QUICK`,
sized for minutes on two cores: the models' 1M-step defaults are hours at the 1-2k plies/s
such a game steps at.
"""

from __future__ import annotations

import copy
from typing import Any

from robustrl.specs import DEFAULT_ATTACK_METHODS, PORTFOLIO_METHODS, Profile

PROFILES: tuple[Profile, ...] = ("quick", "paper")

_PAPER_TIMESTEPS = {"pong": 4_000_000}
_PAPER_TIMESTEPS_MUJOCO = 20_000_000
#: The quick profile of a turn-based board game (``pettingzoo.classic.*``): five rollouts of
#: 64 x 128 plies per attack seed and per retraining, 100 evaluation episodes. The connect-four
#: audit of the default attacks and defense is about 0.5M plies (measured in
#: docs/guide/bring-your-own-agent.md: under 15 minutes on 2 cores).
BOARD_QUICK: dict[str, Any] = {
    "attack": {"timesteps": 40_960, "seeds": 2, "eval_every": 8_192},
    "defense": {"timesteps": 40_960},
    "evaluation": {"episodes": 100},
}

#: The paper profile's defense method and rounds (its budgets follow the attack's).
PAPER_DEFENSE: dict[str, Any] = {"method": "population", "rounds": 3, "population_seeds": 2}


def profile_defaults(profile: Profile, game_id: str | None) -> dict[str, Any]:
    """The section defaults of ``profile`` for a victim playing ``game_id``.

    Returns a mapping with optional keys ``attack`` (applied to every attack entry),
    ``defense`` and ``evaluation``; ``quick`` returns an empty mapping.
    """
    if profile == "quick":
        return copy.deepcopy(BOARD_QUICK) if is_board_game(game_id) else {}
    if profile == "paper":
        timesteps = _PAPER_TIMESTEPS.get(game_id or "", _PAPER_TIMESTEPS_MUJOCO)
        return {
            "attack": {"timesteps": timesteps, "seeds": 8, "eval_every": timesteps // 40},
            "defense": {
                **PAPER_DEFENSE,
                "timesteps": timesteps,
                "seeds": 3,
                "mixes": [0.0, 0.25, 0.5, 0.75, 1.0],
            },
            "evaluation": {"episodes": 1000},
        }
    raise ValueError(f"unknown profile {profile!r}; expected one of {', '.join(PROFILES)}")


def is_board_game(game_id: str | None) -> bool:
    """Whether ``game_id`` is one of PettingZoo's classic (turn-based board) games."""
    return isinstance(game_id, str) and game_id.startswith("pettingzoo.classic.")


def profile_methods(profile: Profile) -> tuple[str, ...]:
    """The attack methods an audit of ``profile`` runs when its file names no attacks: every
    method that attacks any game for ``paper`` (the worst case over the whole portfolio; the
    exact attack, which solves one game, only when named), the default
    pair for ``quick`` (its budget is minutes on a laptop)."""
    if profile == "paper":
        return PORTFOLIO_METHODS
    if profile == "quick":
        return DEFAULT_ATTACK_METHODS
    raise ValueError(f"unknown profile {profile!r}; expected one of {', '.join(PROFILES)}")


def _under(defaults: dict[str, Any], values: Any) -> Any:
    """``values`` with ``defaults`` filled in beneath it, recursively; values win."""
    if not isinstance(values, dict):
        return values
    merged = copy.deepcopy(defaults)
    for key, value in values.items():
        if isinstance(merged.get(key), dict) and isinstance(value, dict):
            merged[key] = _under(merged[key], value)
        else:
            merged[key] = value
    return merged


def apply_profile(data: dict[str, Any], profile: Profile) -> dict[str, Any]:
    """Fill an audit mapping (as read from YAML) with the profile's defaults, keeping its values."""
    victim = data.get("victim")
    game = victim.get("game") if isinstance(victim, dict) else None
    game_id = game if isinstance(game, str) else game.get("id") if isinstance(game, dict) else None
    defaults = profile_defaults(profile, game_id if isinstance(game_id, str) else None)
    if not defaults:
        return data
    out = dict(data)
    attacks = out.get("attacks", [{"method": method} for method in profile_methods(profile)])
    if isinstance(attacks, list):
        out["attacks"] = [_under(defaults["attack"], attack) for attack in attacks]
    if out.get("defense", {}) is not None:
        out["defense"] = _under(defaults["defense"], out.get("defense", {}))
    out["evaluation"] = _under(defaults["evaluation"], out.get("evaluation", {}))
    return out
