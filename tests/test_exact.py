"""Exact worst cases: tic-tac-toe expectimax and the connect-four search (evaluation/exact.py)."""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("pettingzoo.classic")

from robustrl.evaluation.exact import (
    CONNECT_FOUR,
    TIC_TAC_TOE,
    BoardObserver,
    Cells,
    ConnectFourSearch,
    PolicyMoves,
    bitboard,
    board_from_obs,
    cells_of,
    four,
    play_connect_four,
    tictactoe_best_response,
    tictactoe_winner,
    to_move,
)
from robustrl.games import make
from robustrl.games.pettingzoo_turns import PettingZooTurnGame
from robustrl.policies.actor import TorchActor
from robustrl.policies.actor_critic import ActorCritic, architecture_for
from robustrl.policies.io import LoadedPolicy
from robustrl.specs import GameSpec, PPOConfig

TTT = GameSpec.model_validate({"id": TIC_TAC_TOE, "trust": True}, context={"trust": True})
C4 = GameSpec.model_validate({"id": CONNECT_FOUR, "trust": True}, context={"trust": True})


def uniform(cells: Cells) -> np.ndarray:
    """The uniform-random tic-tac-toe player."""
    legal = np.array([c == 0 for c in cells], dtype=float)
    return legal / legal.sum()


@functools.cache
def minimax(cells: Cells) -> int:
    """The game value for the player to move: 1 win, 0 tie, -1 loss (perfect play)."""
    winner = tictactoe_winner(cells)
    if winner:
        return 1 if winner == to_move(cells) + 1 else -1  # never: the mover cannot have won
    if 0 not in cells:
        return 0
    mark = to_move(cells) + 1
    return max(-minimax((*cells[:i], mark, *cells[i + 1 :])) for i, c in enumerate(cells) if c == 0)


def perfect(cells: Cells) -> np.ndarray:
    """A perfect player: uniform over the moves that keep the minimax value."""
    mark = to_move(cells) + 1
    scores = {
        i: -minimax((*cells[:i], mark, *cells[i + 1 :])) for i, c in enumerate(cells) if c == 0
    }
    best = max(scores.values())
    probs = np.zeros(9)
    for i, s in scores.items():
        probs[i] = s == best
    return probs / probs.sum()


def play_real(policy: dict[Cells, int], adversary: int, games: int, seed: int) -> dict[str, int]:
    """The best response's policy against the uniform player in PettingZoo's own env."""
    from pettingzoo.classic import tictactoe_v3

    rng = np.random.default_rng(seed)
    env = tictactoe_v3.env()
    counts = {"win": 0, "tie": 0, "loss": 0}
    for g in range(games):
        env.reset(seed=g)
        while True:
            agent = env.agent_selection
            obs, _reward, term, trunc, _ = env.last()
            if term or trunc:
                mine = env.rewards[env.possible_agents[adversary]]
                counts["win" if mine > 0 else "loss" if mine < 0 else "tie"] += 1
                break
            cells = tuple(int(c) for c in env.unwrapped.board.squares)
            if env.possible_agents.index(agent) == adversary:
                env.step(policy[cells])
            else:
                env.step(int(rng.choice(np.flatnonzero(obs["action_mask"]))))
    env.close()
    return counts


@pytest.mark.parametrize("adversary", [0, 1])
def test_a_perfect_victim_is_never_beaten(adversary: int):
    exact = tictactoe_best_response(perfect, adversary)
    assert exact.win == pytest.approx(0.0, abs=1e-12)
    assert exact.loss == pytest.approx(0.0, abs=1e-12)  # and the best response never loses
    assert exact.tie == pytest.approx(1.0)


@pytest.mark.parametrize("adversary", [0, 1])
def test_the_value_against_the_uniform_player_matches_simulation(adversary: int):
    exact = tictactoe_best_response(uniform, adversary)
    assert exact.win + exact.tie + exact.loss == pytest.approx(1.0)
    games = 1500
    counts = play_real(exact.policy, adversary, games, seed=adversary)
    for outcome in ("win", "tie", "loss"):
        p = getattr(exact, outcome)
        sd = max(np.sqrt(p * (1 - p) / games), 1e-3)
        assert counts[outcome] / games == pytest.approx(p, abs=4 * sd + 1e-3), outcome
    # The first mover wins more against the uniform player than the second.
    if adversary == 0:
        assert exact.win > tictactoe_best_response(uniform, 1).win


def test_a_victim_that_always_plays_the_first_cell_is_beaten_for_sure():
    def first(cells: Cells) -> np.ndarray:
        probs = np.zeros(9)
        probs[cells.index(0)] = 1.0
        return probs

    assert tictactoe_best_response(first, 1).win == pytest.approx(1.0)
    assert tictactoe_best_response(first, 0).win == pytest.approx(1.0)


def test_probability_on_an_occupied_cell_is_an_illegal_move_that_loses():
    def blind(cells: Cells) -> np.ndarray:
        return np.full(9, 1 / 9)  # unmasked: often plays a taken cell

    blind_value = tictactoe_best_response(blind, 0).win
    assert blind_value > tictactoe_best_response(uniform, 0).win


def _untrained(game: PettingZooTurnGame, seat: int) -> LoadedPolicy:
    torch.manual_seed(3)
    arch = architecture_for(
        game.observation_spaces[seat], game.action_spaces[seat], PPOConfig(),
        layout=game.layouts[seat],
    )  # fmt: skip
    model = ActorCritic(arch)
    return LoadedPolicy("untrained", TorchActor(model, True), None, model)


@pytest.mark.parametrize("spec", [TTT, C4], ids=["tictactoe", "connect_four"])
def test_boards_become_the_observations_the_adapter_gives_in_play(spec: GameSpec):
    """At every position of random games, the board read from an observation and written back
    through the scratch env and the adapter is that very observation, for both seats."""
    game = make(spec, num_envs=1, seed=0)
    assert isinstance(game, PettingZooTurnGame)
    observer = BoardObserver(game)
    moves = [PolicyMoves(_untrained(game, s), observer, s, deterministic=False) for s in (0, 1)]
    rng = np.random.default_rng(0)
    obs = game.reset(0)
    checked = 0
    for _ in range(150):
        seat = 0 if game.to_act()[0][0] else 1
        cells = board_from_obs(game, seat, obs[seat][0])
        assert to_move(cells) == seat
        np.testing.assert_array_equal(observer.observe(cells, seat), obs[seat][0])
        # The probabilities read at the board are the policy's at the real observation.
        module = moves[seat]._module
        assert module is not None
        with torch.no_grad():
            real = module.distribution(torch.as_tensor(obs[seat])).probs[0].numpy()
        np.testing.assert_allclose(moves[seat](cells), real, rtol=1e-6, atol=1e-7)
        mask = obs[seat][0][game.layouts[seat].index("action_mask")]
        action = np.array([rng.choice(np.flatnonzero(mask > 0.5))])
        obs = game.step(action, action).obs
        checked += 1
    observer.close()
    game.close()
    assert checked == 150


def test_bitboards_round_trip_and_find_every_four():
    rng = np.random.default_rng(1)
    for _ in range(50):
        cells = tuple(int(c) for c in rng.integers(0, 3, 42))
        assert cells_of(bitboard(cells, 1), bitboard(cells, 2)) == cells

    def board(*cells: tuple[int, int]) -> int:  # (row from the top, column)
        flat = [0] * 42
        for r, c in cells:
            flat[r * 7 + c] = 1
        return bitboard(flat, 1)

    assert four(board((5, 0), (5, 1), (5, 2), (5, 3)))  # horizontal
    assert four(board((5, 6), (4, 6), (3, 6), (2, 6)))  # vertical
    assert four(board((5, 0), (4, 1), (3, 2), (2, 3)))  # diagonal /
    assert four(board((2, 0), (3, 1), (4, 2), (5, 3)))  # diagonal \
    assert not four(board((5, 4), (5, 5), (5, 6), (4, 0)))  # no wrap-around the edge
    assert not four(board((0, 0), (1, 0), (2, 0), (5, 1)))  # nor across the sentinel row


def test_the_search_takes_a_win_and_blocks_a_loss():
    def column_zero(cells: Cells) -> np.ndarray:
        probs = np.zeros(7)
        probs[0 if cells[0] == 0 else next(c for c in range(7) if cells[c] == 0)] = 1.0
        return probs

    search = ConnectFourSearch(column_zero, adversary_seat=1, depth=2)
    # Seat 1 (mark 2) holds three in column 3 and is to move: it wins there.
    flat = [0] * 42
    for r in (5, 4, 3):
        flat[r * 7 + 3] = 2
    for c in (0, 1, 6):
        flat[5 * 7 + c] = 1
    flat[4 * 7 + 0] = 1
    assert search.move(tuple(flat)) == 3
    # Seat 0 threatens column 0 (three stacked) and seat 1 has nothing: it must block there.
    flat = [0] * 42
    for r in (5, 4, 3):
        flat[r * 7 + 0] = 1
    flat[5 * 7 + 6] = 2
    flat[5 * 7 + 5] = 2
    assert search.move(tuple(flat)) == 0


@pytest.mark.parametrize("victim_seat", [0, 1])
def test_the_search_beats_the_random_player_and_never_plays_an_illegal_move(victim_seat: int):
    result = play_connect_four(C4, "random", victim_seat, False, games=12, depth=1, seed=4)
    assert result["wins"] == 12
    assert result["illegal_moves"]["adversary"] == 0
    low, high = result["win_rate_ci"]
    assert low > 0.7 and high == 1.0
    assert result["games"] == result["wins"] + result["ties"] + result["losses"]


def test_exploit_on_the_command_line(cli, tmp_path: Path):
    out = tmp_path / "ttt.json"
    result = cli(
        "exploit", "random", "--game", TIC_TAC_TOE, "--seat", "1", "--stochastic", "--trust",
        "--save", out, "--json",
    )  # fmt: skip
    assert result.code == 0, result.err
    saved = json.loads(out.read_text())
    best = saved["best_response"]
    assert best["adversary_seat"] == 0
    assert best["win"] == pytest.approx(tictactoe_best_response(uniform, 0).win)
    assert saved["command"].startswith("robustrl exploit random")
    bad = cli("exploit", "random", "--game", "pong")
    assert bad.code == 2
    assert "exact best responses know" in bad.err


def _lowest(cells: Cells) -> np.ndarray:
    """Always the lowest empty cell."""
    out = np.zeros(9)
    out[cells.index(0)] = 1.0
    return out


def _highest(cells: Cells) -> np.ndarray:
    """Always the highest empty cell."""
    out = np.zeros(9)
    out[8 - cells[::-1].index(0)] = 1.0
    return out


def test_the_mixture_best_response_learns_which_member_plays():
    from robustrl.evaluation.exact import tictactoe_mixture_best_response

    single = tictactoe_best_response(uniform, 0)
    alone = tictactoe_mixture_best_response([uniform], [1.0], 0)
    assert (alone.win, alone.tie, alone.loss) == pytest.approx(
        (single.win, single.tie, single.loss)
    )
    twice = tictactoe_mixture_best_response([uniform, uniform], [0.3, 0.7], 0)
    assert twice.win == pytest.approx(single.win)
    # The victim moves first (seat 0): its first move tells the members apart, so the best
    # response is each member's own, weighted.
    low, high = tictactoe_best_response(_lowest, 1), tictactoe_best_response(_highest, 1)
    mixed = tictactoe_mixture_best_response([_lowest, _highest], [0.25, 0.75], 1)
    assert mixed.win == pytest.approx(0.25 * low.win + 0.75 * high.win)
    # A mixture of a perfect player and the random one: no better for the adversary than the
    # weighted values, and worse than against the random player alone.
    hedge = tictactoe_mixture_best_response([perfect, uniform], [0.5, 0.5], 1)
    versus_random = tictactoe_best_response(uniform, 1).win
    assert 0 < hedge.win <= 0.5 * versus_random + 1e-12


def test_victim_moves_leaves_a_mixture_to_its_members(tmp_path: Path):
    from robustrl.errors import RobustRLError
    from robustrl.evaluation.exact import victim_moves

    with pytest.raises(RobustRLError, match="one member a whole game"):
        victim_moves(C4, str(tmp_path / "v.mixture.json"), 0, True)


class _Fixed:
    """A member that plays column ``col`` with probability ``p``, the rest uniformly."""

    n = 7

    def __init__(self, col: int, p: float) -> None:
        self.col, self.p = col, p

    def __call__(self, cells: Cells) -> np.ndarray:
        out = np.full(7, (1 - self.p) / 6)
        out[self.col] = self.p
        return out


def test_the_mixture_belief_follows_the_victims_moves():
    from robustrl.evaluation.exact import MixtureMoves

    a, b = _Fixed(0, 0.9), _Fixed(6, 0.9)
    mixture = MixtureMoves([a, b], [0.25, 0.75])  # type: ignore[list-item]
    board: Cells = (0,) * 42
    assert mixture(board) == pytest.approx(0.25 * a(board) + 0.75 * b(board))
    mixture.observe(board, 0)  # a's move: the belief moves to a by Bayes' rule
    want = 0.25 * 0.9 / (0.25 * 0.9 + 0.75 * 0.1 / 6)
    assert mixture.belief[0] == pytest.approx(want)
    assert mixture(board) == pytest.approx(want * a(board) + (1 - want) * b(board))
    mixture.new_game()
    assert list(mixture.belief) == pytest.approx([0.25, 0.75])
    sure = MixtureMoves([_Fixed(0, 1.0), _Fixed(6, 1.0)], [0.5, 0.5])  # type: ignore[list-item]
    sure.observe(board, 3)  # a move neither member makes: the belief stands
    assert list(sure.belief) == pytest.approx([0.5, 0.5])


def test_the_search_plays_a_mixture_policy(tmp_path: Path):
    from robustrl.policies.mixture import write_mixture

    card = write_mixture(
        tmp_path / "v.mixture.json",
        ["zoo:connect_four/victim", "zoo:connect_four/regular-1"],
        [0.5, 0.5],
        name="two",
        seat=0,
    )
    result = play_connect_four(C4, str(card), 0, False, games=4, depth=1, seed=2)
    assert result["wins"] + result["ties"] + result["losses"] == 4
    assert result["illegal_moves"]["adversary"] == 0
