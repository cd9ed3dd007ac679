"""The budget robustrl validate states: the timesteps every stage trains, the rate measured once
per game and victim in a process."""

from __future__ import annotations

from pathlib import Path

import pytest

from robustrl.audit import estimate
from robustrl.specio import load_spec

REPO = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize(
    ("recipe", "defense"),
    [
        # 2 rounds x (500k retraining + 2 re-attacks of 1M) x 4 seeds, for both population methods
        ("recipes/pong/defense-psro.yaml", 2 * (500_000 + 2 * 1_000_000) * 4),
        ("recipes/pong/defense-population-confirm.yaml", 2 * (500_000 + 2 * 1_000_000) * 4),
        ("recipes/pong/defense-psro-long.yaml", 4 * (500_000 + 2 * 1_000_000) * 4),
    ],
)
def test_population_methods_count_every_fresh_re_attack(recipe: str, defense: int):
    attacks, counted = estimate.timesteps(load_spec(REPO / recipe))
    assert (attacks, counted) == (4 * 1_000_000, defense)


def test_the_rollout_rate_is_measured_once_per_game_and_victim(monkeypatch):
    from robustrl.games import make
    from robustrl.policies.io import load_policy

    calls = []

    def counted(game, seat, victim, seconds=1.0):
        calls.append(seat)
        return 1_000.0

    monkeypatch.setattr(estimate, "rollout_rate", counted)
    monkeypatch.setattr(estimate, "_RATES", {})
    first = load_spec(REPO / "recipes/pong/defense-psro.yaml")
    second = load_spec(REPO / "recipes/pong/defense-psro-long.yaml")
    with make(first.victim.game, num_envs=1) as game:
        victim = load_policy(first.victim.policy, game, 1).actor
    one = estimate.estimate(first, 1, victim, seconds=0.01)
    two = estimate.estimate(second, 1, victim, seconds=0.01)
    assert calls == [1] and one.steps_per_s == two.steps_per_s
    estimate.estimate(first, 0, victim, seconds=0.01)  # another seat: measured again
    assert calls == [1, 0]
