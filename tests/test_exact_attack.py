"""Attack method ``exact``: the solved best response, distilled into an adversary network."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pettingzoo.classic")

from pydantic import ValidationError

from robustrl.evaluation.exact import (
    TIC_TAC_TOE,
    Cells,
    tictactoe_best_response,
    tictactoe_reach,
    tictactoe_value,
)
from robustrl.profiles import profile_methods
from robustrl.results import Verdict
from robustrl.specs import EXACT_GAME, AuditSpec, parse_attack

VICTIM = "zoo:tic_tac_toe/victim"


def uniform(cells: Cells) -> np.ndarray:
    legal = np.array([c == 0 for c in cells], dtype=float)
    return legal / legal.sum()


def one_hot(policy: dict[Cells, int]):
    def moves(cells: Cells) -> np.ndarray:
        out = np.zeros(9)
        out[policy[cells]] = 1.0
        return out

    return moves


def audit(game: str, attack: dict, deterministic: bool = True, **extra) -> AuditSpec:
    victim = {"id": game, "trust": True}
    return AuditSpec.model_validate(
        {
            "victim": {"game": victim, "seat": 0, "policy": VICTIM, "deterministic": deterministic},
            "attacks": [attack],
            "defense": None,
            **extra,
        },
        context={"trust": True},
    )


def test_the_game_the_exact_attack_solves_is_the_one_the_solver_knows():
    assert EXACT_GAME == TIC_TAC_TOE


def test_random_against_random_has_the_known_first_mover_odds():
    # Tic-tac-toe between two uniform players: the first mover wins 58.49%, the second
    # 28.81%, and 12.70% are ties, as every enumeration of the game finds.
    win, tie, loss = tictactoe_value(uniform, uniform, 0)
    assert win == pytest.approx(0.5849, abs=5e-4)
    assert tie == pytest.approx(0.1270, abs=5e-4)
    assert win + tie + loss == pytest.approx(1.0)
    win1, tie1, loss1 = tictactoe_value(uniform, uniform, 1)
    assert (win1, tie1, loss1) == pytest.approx((loss, tie, win))


@pytest.mark.parametrize("seat", [0, 1])
def test_playing_the_best_responses_moves_achieves_its_value(seat: int):
    best = tictactoe_best_response(uniform, seat)
    value = tictactoe_value(one_hot(best.policy), uniform, seat)
    assert value == pytest.approx((best.win, best.tie, best.loss), abs=1e-12)


def test_an_illegal_adversary_move_loses():
    def occupied(cells: Cells) -> np.ndarray:  # always the first occupied cell, if any
        out = np.zeros(9)
        filled = [i for i, c in enumerate(cells) if c]
        out[filled[0] if filled else 0] = 1.0
        return out

    assert tictactoe_value(occupied, uniform, 1) == pytest.approx((0.0, 0.0, 1.0))


def test_the_reached_boards_are_the_adversarys_with_their_probabilities():
    best = tictactoe_best_response(uniform, 1)
    reach = tictactoe_reach(best.policy, uniform, 1)
    assert all(sum(1 for c in b if c) % 2 == 1 for b in reach)  # seat 1 moves after odd plies
    first = {b: p for b, p in reach.items() if sum(1 for c in b if c) == 1}
    assert len(first) == 9 and sum(first.values()) == pytest.approx(1.0)
    for plies in (3, 5, 7):  # a layer's probabilities sum to the games still going there
        layer = sum(p for b, p in reach.items() if sum(1 for c in b if c) == plies)
        assert 0 < layer <= 1 + 1e-12
    assert set(reach) <= set(best.policy)


def test_the_exact_attack_is_refused_on_another_game():
    with pytest.raises(ValidationError, match=r"attacks\.0|attacks\[0\]\.method: exact attacks"):
        audit("pettingzoo.classic.connect_four_v3:env", {"method": "exact"})


def test_the_exact_attack_has_no_stealth_penalty():
    with pytest.raises(ValidationError, match="detection_penalty"):
        parse_attack({"method": "exact", "detection_penalty": {"monitor": "m", "coef": 1.0}})


def test_the_paper_portfolio_leaves_the_one_game_attack_out():
    assert "exact" not in profile_methods("paper")
    assert {"baseline", "guided", "imap", "apl", "curriculum"} <= set(profile_methods("paper"))


def test_the_exact_attack_solves_and_distills_the_best_response(tmp_path: Path):
    from robustrl import api
    from robustrl.evaluation.exact import tictactoe_exact

    # The victim samples its moves: the best response wins 0.92, not every game.
    spec = audit(TIC_TAC_TOE, {"method": "exact", "seeds": 1}, False, evaluation={"episodes": 200})
    result = api.attack(spec, tmp_path / "run", progress=False)[0]
    seed = result.per_seed[0]
    metrics = seed.metrics
    deterministic = spec.victim.deterministic
    exact = tictactoe_exact(spec.victim.game, VICTIM, 0, deterministic)["best_response"]
    assert metrics["exact_win"] == pytest.approx(exact["win"])
    # The network plays the best response: its own exact value is the best response's.
    assert metrics["adversary_exact_win"] == pytest.approx(exact["win"], abs=1e-9)
    assert metrics["distill_lowest_probability"] >= 0.99
    assert seed.timesteps == 0 and [p.timesteps for p in seed.curve] == [0]
    # Played in the environment, it wins about as often as the exact value says.
    low, high = seed.final.win_rate_ci
    assert low <= exact["win"] <= high
    # The audit's summary says it was solved, not "after 40,960 timesteps" of training.
    text = Verdict.build([result], None, 0.5).summary
    assert "solved, not trained" in text and "needs no timesteps to reach 50%" in text


def test_attack_method_exact_on_another_game_exits_2_before_writing(cli, repo, tmp_path: Path):
    out = tmp_path / "run"
    result = cli("attack", repo / "recipes/pong/victim.yaml", "--method", "exact", "--out", out)
    assert result.code == 2
    assert "--method: exact attacks only" in result.err and "'pong'" in result.err
    assert not out.exists()


def test_a_solved_attack_takes_no_timesteps_in_the_budget():
    from robustrl.audit.estimate import timesteps

    spec = audit(TIC_TAC_TOE, {"method": "exact", "seeds": 3, "timesteps": 50_000})
    assert spec.attacks[0].training_timesteps == 0
    assert timesteps(spec) == (0, 0)
