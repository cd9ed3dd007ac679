"""The connect-four minimax players: competent normal opponents that know nothing of the victim."""

from __future__ import annotations

import numpy as np
import pytest

from robustrl.errors import GameError, PolicyLoadError
from robustrl.evaluation.exact import board_from_obs
from robustrl.evaluation.matches import play_match
from robustrl.games import connect_four, make
from robustrl.games.connect_four import CONNECT_FOUR, bitboard, move_values, negamax, plane_bits
from robustrl.games.pettingzoo_turns import PettingZooTurnGame
from robustrl.games.scripted import NAMED_ONLY, SCRIPTED, MinimaxPlayer, scripted_player
from robustrl.games.tictactoe import TIC_TAC_TOE
from robustrl.policies.actor import ScriptedActor
from robustrl.policies.io import load_policy
from robustrl.specs import SCRIPTED_POLICIES, GameSpec, PolicyRef

C4 = GameSpec.model_validate({"id": CONNECT_FOUR, "trust": True}, context={"trust": True})
TTT = GameSpec.model_validate({"id": TIC_TAC_TOE, "trust": True}, context={"trust": True})


def _after(game: PettingZooTurnGame, columns: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """The observations of both seats after the first player and the second drop ``columns``
    in turn (one environment)."""
    obs = game.reset(0)
    for col in columns:
        action = np.array([col])
        obs = game.step(action, action).obs
    return obs


def _to_move(game: PettingZooTurnGame) -> int:
    return 0 if game.to_act()[0][0] else 1


@pytest.fixture()
def c4():
    game = make(C4, num_envs=1, seed=0)
    assert isinstance(game, PettingZooTurnGame)
    yield game
    game.close()


def test_an_observation_plane_reads_as_the_board_the_search_uses(c4):
    obs = _after(c4, [3, 3, 0, 6, 0])
    seat = _to_move(c4)
    cells = board_from_obs(c4, seat, obs[seat][0])
    layout = c4.layouts[seat]
    mark = 1 + seat
    assert plane_bits(obs[seat][0][layout.index("self")]) == bitboard(cells, mark)
    assert plane_bits(obs[seat][0][layout.index("opponent")]) == bitboard(cells, 3 - mark)


def test_a_search_takes_a_win_and_blocks_one(c4):
    # The first player has three stacked in column 0 and is to move: every depth wins there.
    obs = _after(c4, [0, 6, 0, 6, 0, 5])
    assert _to_move(c4) == 0
    for depth in (1, 2, 3):
        assert MinimaxPlayer(c4, 0, depth, seed=1).act(obs[0]).tolist() == [0]
    # The second player must stop that stack: minimax-2 sees the reply.
    obs = _after(c4, [0, 6, 0, 5, 0])
    assert _to_move(c4) == 1
    for depth in (2, 3, 4):
        assert MinimaxPlayer(c4, 1, depth, seed=1).act(obs[1]).tolist() == [0]


def test_a_search_never_plays_a_full_column_and_ties_are_broken_at_random(c4):
    obs = _after(c4, [3, 3, 3, 3, 3, 3])  # column 3 full
    moves = {int(MinimaxPlayer(c4, 0, 1, seed=s).act(obs[0])[0]) for s in range(30)}
    assert 3 not in moves and len(moves) > 1
    assert sorted(move_values(0, 0, 2)) == list(range(7))


def test_negamax_is_the_negated_value_of_the_other_side():
    bottom = [0] * 35 + [1, 1, 0, 0, 0, 0, 2]
    mine, theirs = bitboard(bottom, 1), bitboard(bottom, 2)
    assert connect_four.heuristic(mine, theirs) == -connect_four.heuristic(theirs, mine)
    # With two in a row of its own and an open end, the side to move is ahead.
    assert negamax(mine, theirs, 1, -np.inf, np.inf) > 0
    # Alpha-beta returns the plain minimax value.
    assert negamax(mine, theirs, 3, -np.inf, np.inf) == pytest.approx(_plain(mine, theirs, 3))


def _plain(mine: int, theirs: int, depth: int) -> float:
    mask = mine | theirs
    if mask == connect_four.FULL:
        return 0.0
    if depth == 0:
        return connect_four.heuristic(mine, theirs)
    moves = [c for c in connect_four.ORDER if connect_four.legal(mask, c)]
    for col in moves:
        if connect_four.four(mine | connect_four.stone(mask, col)):
            return 1.0 + 0.01 * depth
    return max(-_plain(theirs, mine | connect_four.stone(mask, c), depth - 1) for c in moves)


def test_minimax_2_beats_the_random_player_and_plays_the_same_games_from_the_same_seed():
    def match(seed: int) -> tuple[int, int]:
        game = make(C4, num_envs=4, seed=seed)
        try:
            me = ScriptedActor(scripted_player("minimax-2", game, 1, seed=seed))
            other = ScriptedActor(scripted_player("random", game, 0, seed=seed))
            result = play_match(game, 1, me, other, episodes=12, seed=seed)
        finally:
            game.close()
        return result.wins, int(result.mean_length * 1000)

    wins, length = match(3)
    assert wins >= 11
    assert match(3) == (wins, length)


def test_minimax_is_a_policy_reference_and_refuses_other_games_and_depths():
    assert PolicyRef(ref="minimax-3").kind == "scripted"
    with pytest.raises(ValueError, match="minimax-1"):
        PolicyRef(ref="minimax-10")
    assert set(SCRIPTED_POLICIES) == {*SCRIPTED, *NAMED_ONLY}
    pong = make("pong", num_envs=1, seed=0)
    try:
        with pytest.raises(PolicyLoadError, match="connect four and tic-tac-toe only"):
            load_policy("minimax-2", pong, 1)
    finally:
        pong.close()
    game = make(C4, num_envs=1, seed=0)
    try:
        with pytest.raises(GameError, match="1 to 4"):
            MinimaxPlayer(game, 1, 7)
    finally:
        game.close()


@pytest.mark.parametrize("seat", [0, 1])
def test_minimax_9_plays_tic_tac_toe_perfectly(seat: int, scripted_match):
    assert scripted_match(TTT, "minimax-9", "random", seat, 40, 5).losses == 0
    assert scripted_match(TTT, "minimax-9", "minimax-9", seat, 12, 6).ties == 12
    assert scripted_match(TTT, "minimax-9", "minimax-1", seat, 20, 7).losses == 0
