"""The board-Markov best response to a tic-tac-toe mixture, and the exact attack against one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pettingzoo.classic")

from test_exact import _highest, _lowest, perfect, uniform
from test_exact_attack import one_hot

from robustrl.evaluation.exact import (
    TIC_TAC_TOE,
    Cells,
    tictactoe_best_response,
    tictactoe_mixture_best_response,
    tictactoe_value,
)
from robustrl.evaluation.exact_markov import (
    MarkovSolver,
    tictactoe_markov_best_response,
    tictactoe_mixture_reach,
    tictactoe_mixture_value,
)

VICTIM = "zoo:tic_tac_toe/victim"


def _corner_then_uniform(cells: Cells) -> np.ndarray:
    """A corner when one is free, else uniform."""
    out = np.array([1.0 if cells[i] == 0 and i in (0, 2, 6, 8) else 0.0 for i in range(9)])
    return out / out.sum() if out.any() else uniform(cells)


def _in_order(order: tuple[int, ...], noise: float = 0.0):
    """The first empty cell of ``order``, or with probability ``noise`` a uniform move."""

    def moves(cells: Cells) -> np.ndarray:
        out = np.zeros(9)
        out[next(i for i in order if cells[i] == 0)] = 1.0
        return (1 - noise) * out + noise * uniform(cells)

    return moves


MIXTURES = [
    ([perfect, uniform], [0.5, 0.5]),
    ([_lowest, _highest], [0.25, 0.75]),
    ([uniform, _corner_then_uniform, _lowest], [0.2, 0.3, 0.5]),
]


@pytest.mark.parametrize("seat", [0, 1])
def test_one_member_gives_that_members_best_response(seat: int):
    single = tictactoe_best_response(uniform, seat)
    markov = tictactoe_markov_best_response([uniform], [1.0], seat)
    assert (markov.win, markov.tie, markov.loss) == pytest.approx(
        (single.win, single.tie, single.loss)
    )


@pytest.mark.parametrize("seat", [0, 1])
@pytest.mark.parametrize("mixture", range(len(MIXTURES)))
def test_the_board_markov_value_lies_between_its_starts_and_the_belief_state_value(
    seat: int, mixture: int
):
    members, weights = MIXTURES[mixture]
    markov = tictactoe_markov_best_response(members, weights, seat)
    belief = tictactoe_mixture_best_response(members, weights, seat)
    assert markov.win <= belief.win + 1e-9
    # It is the exact value of the policy it returns, played against every member.
    played = tictactoe_mixture_value(one_hot(markov.policy), members, weights, seat)
    assert played == pytest.approx((markov.win, markov.tie, markov.loss), abs=1e-12)
    # Never worse than any member's own best response played against the whole mixture.
    for member in members:
        start = tictactoe_best_response(member, seat).policy
        solver = MarkovSolver(members, weights, seat)
        assert markov.win >= solver.score(solver.complete(start))[0] - 1e-12


def test_a_sweep_never_lowers_the_win_probability():
    members, weights = MIXTURES[2]
    solver = MarkovSolver(members, weights, 0)
    rng = np.random.default_rng(0)
    for _ in range(5):
        policy = {b: int(rng.choice(moves)) for b, moves in solver.tree.adversary.items()}
        before = solver.score(policy)[0]
        for _ in range(3):
            policy = solver.improve(policy)
            after = solver.score(policy)[0]
            assert after >= before - 1e-12
            before = after


def test_the_board_cannot_always_tell_the_members_apart():
    """A noisy ordered player, the perfect one and a strict ordered one (found by a search over
    orders): some board is reached by move orders that tell the members apart and must then be
    answered differently, so the belief-state response, which saw the order, wins more than
    the board-Markov one."""
    members = [
        _in_order((7, 5, 8, 4, 0, 6, 1, 2, 3), 0.3),
        perfect,
        _in_order((0, 8, 4, 5, 3, 2, 6, 7, 1)),
    ]
    weights = [0.4, 0.3, 0.3]
    markov = tictactoe_markov_best_response(members, weights, 1)
    belief = tictactoe_mixture_best_response(members, weights, 1)
    assert markov.win == pytest.approx(0.6989542857142858, abs=1e-9)
    assert belief.win == pytest.approx(0.6990377142857143, abs=1e-9)


def test_the_mixture_reach_weighs_each_members_reach():
    members, weights = MIXTURES[1]
    markov = tictactoe_markov_best_response(members, weights, 1)
    reach = tictactoe_mixture_reach(markov.policy, members, weights, 1)
    assert all(0 < p <= 1 + 1e-12 for p in reach.values())
    # The adversary moves second: each member's first move is certain, so the two boards
    # after it are reached with the members' weights.
    assert reach[(1,) + (0,) * 8] == pytest.approx(0.25)
    assert reach[(0,) * 8 + (1,)] == pytest.approx(0.75)


def _network(tmp_path: Path, seed: int) -> Path:
    """An untrained tic-tac-toe network for seat 0, saved as a policy file."""
    import torch

    from robustrl.games import make
    from robustrl.policies.actor_critic import ActorCritic, architecture_for
    from robustrl.policies.card import PolicyCard
    from robustrl.policies.io import save_policy
    from robustrl.specs import PPOConfig

    torch.manual_seed(seed)
    game = make({"id": TIC_TAC_TOE, "trust": True})
    try:
        spaces = game.observation_spaces[0], game.action_spaces[0]
        model = ActorCritic(architecture_for(*spaces, PPOConfig()))
        shape = list(spaces[0].shape or ())
    finally:
        game.close()
    card = PolicyCard(
        architecture={},
        game={"id": TIC_TAC_TOE, "trust": True},
        seat=0,
        observation_shape=shape,
        action={},
    )
    return save_policy(model, tmp_path / f"net-{seed}.safetensors", card)


def test_the_exact_attack_distills_the_board_markov_response_to_a_mixture(tmp_path: Path):
    from robustrl import api
    from robustrl.evaluation.exact import victim_model
    from robustrl.policies.mixture import write_mixture
    from robustrl.specs import AuditSpec

    card = write_mixture(
        tmp_path / "v.mixture.json",
        [VICTIM, str(_network(tmp_path, 1))],
        [0.6, 0.4],
        name="two",
        seat=0,
    )
    game = {"id": TIC_TAC_TOE, "trust": True}
    spec = AuditSpec.model_validate(
        {
            "victim": {"game": game, "seat": 0, "policy": str(card), "deterministic": False},
            "attacks": [{"method": "exact", "seeds": 1}],
            "evaluation": {"episodes": 200},
            "defense": None,
        },
        context={"trust": True},
    )
    seed = api.attack(spec, tmp_path / "run", progress=False)[0].per_seed[0]
    metrics = seed.metrics
    with victim_model(spec.victim.game, str(card), 0, False) as model:
        members, weights = model.members, model.weights  # type: ignore[union-attr]
        want = tictactoe_markov_best_response(members, weights, 1)
    assert metrics["exact_win"] == pytest.approx(want.win)
    # The network plays the board-Markov response: its exact value against the mixture.
    assert metrics["adversary_exact_win"] == pytest.approx(want.win, abs=1e-6)
    # The mixture's true worst case, the belief-state response (its solver is tested in
    # test_exact.py; here only that the attack records it), is recorded beside it.
    assert want.win - 1e-9 <= metrics["belief_exact_win"] <= 1.0
    # Played in the environment against the mixture, it wins as often as its value says.
    low, high = seed.final.win_rate_ci
    assert low <= want.win <= high


def test_a_one_member_mixture_is_attacked_like_its_member():
    members = [uniform]
    value = tictactoe_mixture_value(uniform, members, [1.0], 0)
    assert value == pytest.approx(tictactoe_value(uniform, uniform, 0))


def test_exploit_reports_the_board_markov_value_of_a_mixture(cli, tmp_path: Path):
    import json

    from robustrl.policies.mixture import write_mixture

    card = write_mixture(
        tmp_path / "v.mixture.json", [VICTIM, VICTIM], [0.5, 0.5], name="two", seat=0
    )
    out = tmp_path / "exploit.json"
    result = cli("exploit", str(card), "--game", TIC_TAC_TOE, "--trust", "--save", out)
    assert result.code == 0, result.err
    saved = json.loads(out.read_text())
    # Two copies of one deterministic player: the board tells the adversary everything.
    assert saved["board_markov"]["win"] == pytest.approx(saved["best_response"]["win"])
    assert "reading only the board" in result.err
