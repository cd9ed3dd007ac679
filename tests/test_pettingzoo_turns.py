"""Turn-based PettingZoo AEC environments (connect four, tic-tac-toe) as batched Games."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo import AECEnv

import robustrl.games as games
from robustrl.errors import GameError
from robustrl.games import ONGOING, TIE, WIN_0, WIN_1, Game, StepResult
from robustrl.games.pettingzoo_adapter import PettingZooGame
from robustrl.games.pettingzoo_turns import PettingZooTurnGame
from robustrl.games.testing import GameCheckError, check_game

pytest.importorskip("pettingzoo.classic")

C4 = "pettingzoo.classic.connect_four_v3:env"
TTT = "pettingzoo.classic.tictactoe_v3:env"

#: Tic-tac-toe scripts (square indices, the players alternating, seat 0 first).
TTT_WIN = [0, 4, 1, 5, 2]  # seat 0 completes the line 0-1-2 at its third move
TTT_DRAW = [0, 4, 8, 2, 6, 3, 5, 7, 1]  # nine moves, no line for anyone


def make(path: str, num_envs: int = 2, seed: int | None = 0, **kwargs: Any) -> Game:
    return games.make({"id": path, "trust": True}, num_envs=num_envs, seed=seed, **kwargs)


def moves_for(game: Game, moves: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Seat actions that play ``moves`` (one per copy) for whichever seat is to act; the other
    seat is given action 0 (ignored)."""
    acting = game.to_act()
    assert acting is not None
    moves = np.asarray(moves, dtype=np.int64)
    return np.where(acting[0], moves, 0), np.where(acting[1], moves, 0)


def first_legal(game: Game, obs: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """The lowest legal action of the seat to act, per copy."""
    acting = game.to_act()
    assert acting is not None
    mask = game.layouts[0].index("action_mask")
    masks = np.where(acting[0][:, None], obs[0][:, mask], obs[1][:, mask])
    return masks.argmax(axis=1)


def random_legal(
    game: Game, obs: tuple[np.ndarray, np.ndarray], rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Uniform random legal moves for the seat to act (from its action mask)."""
    mask = game.layouts[0].index("action_mask")
    drawn = []
    for seat in (0, 1):
        allowed = obs[seat][:, mask] > 0.5
        scores = rng.random(allowed.shape) + allowed  # legal actions score above 1
        drawn.append(scores.argmax(axis=1))
    return drawn[0], drawn[1]


# -- spaces and layouts ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("path", "board", "actions", "seats"),
    [(C4, 42, 7, ("player_0", "player_1")), (TTT, 9, 9, ("player_1", "player_2"))],
    ids=["connect_four", "tictactoe"],
)
def test_classic_boards_have_self_opponent_and_action_mask_slices(
    path: str, board: int, actions: int, seats: tuple[str, str]
) -> None:
    game = make(path)
    assert isinstance(game, PettingZooTurnGame)
    assert game.turn_based is True and game.symmetric is True
    assert game.seat_names == seats and game.max_steps == 0
    assert game.action_spaces == (spaces.Discrete(actions), spaces.Discrete(actions))
    size = 2 * board + actions
    for space, layout in zip(game.observation_spaces, game.layouts, strict=True):
        assert space == spaces.Box(0.0, 1.0, (size,), np.float32)
        assert layout.names == ("self", "opponent", "action_mask")
        assert layout.index("self") == slice(0, board)
        assert layout.index("opponent") == slice(board, 2 * board)
        assert layout.index("action_mask") == slice(2 * board, size)
        assert int(layout.mask("opponent").sum()) == board
    described = game.describe()
    assert described["turn_based"] is True and described["id"] == path
    assert described["layouts"][1]["action_mask"] == [2 * board, size]
    np.testing.assert_array_equal(game.illegal_moves, [0, 0])
    game.close()


def test_connect_four_board_is_flattened_plane_major() -> None:
    game = make(C4, num_envs=1)
    obs = game.reset(seed=0)
    np.testing.assert_array_equal(obs[0][0, :84], 0.0)  # an empty board
    result = game.step(np.array([3]), np.array([0]))  # player_0 drops a piece in column 3
    board = game.layouts[0]
    mine = result.obs[0][0, board.index("self")].reshape(6, 7)
    theirs = result.obs[1][0, board.index("opponent")].reshape(6, 7)
    expected = np.zeros((6, 7))
    expected[5, 3] = 1.0  # the bottom row of column 3
    np.testing.assert_array_equal(mine, expected)
    np.testing.assert_array_equal(theirs, expected)  # player_1 sees it as the opponent's piece
    assert result.obs[0][0, board.index("opponent")].sum() == 0
    assert result.obs[1][0, board.index("self")].sum() == 0
    # The same as the env's own (H, W, C) observation, transposed to (C, H, W).
    env = game._envs[0]
    raw = env.observe("player_1")
    flat = np.concatenate([raw["observation"].transpose(2, 0, 1).reshape(-1), raw["action_mask"]])
    np.testing.assert_array_equal(result.obs[1][0], flat)
    game.close()


# -- turns -------------------------------------------------------------------------------------


def test_seats_alternate_and_only_the_mover_has_an_action_mask() -> None:
    game = make(C4, num_envs=3)
    obs = game.reset(seed=0)
    mask = game.layouts[0].index("action_mask")
    acting0, acting1 = game.to_act()
    assert acting0.dtype == np.bool_ and acting0.shape == (3,)
    assert acting0.all() and not acting1.any()  # player_0 moves first
    np.testing.assert_array_equal(obs[0][:, mask], 1.0)
    np.testing.assert_array_equal(obs[1][:, mask], 0.0)  # "not your turn"
    result = game.step(np.array([0, 1, 2]), np.array([6, 6, 6]))
    acting0, acting1 = game.to_act()
    assert not acting0.any() and acting1.all()
    np.testing.assert_array_equal(result.obs[0][:, mask], 0.0)
    np.testing.assert_array_equal(result.obs[1][:, mask], 1.0)
    # seat 1's 6 was ignored: only seat 0's piece is on each board, in its own column
    for i, column in enumerate((0, 1, 2)):
        board = result.obs[0][i, game.layouts[0].index("self")].reshape(6, 7)
        assert board.sum() == 1 and board[5, column] == 1
    game.step(np.array([0, 0, 0]), np.array([4, 4, 4]))
    acting0, _ = game.to_act()
    assert acting0.all()
    game.close()


def test_the_action_of_the_seat_not_to_move_is_ignored() -> None:
    a, b = make(TTT, num_envs=4, seed=None), make(TTT, num_envs=4, seed=None)
    obs_a, _ = a.reset(seed=5), b.reset(seed=5)
    other = np.random.default_rng(1)
    for _ in range(20):  # more than two games per copy
        moves = first_legal(a, obs_a)
        acting = a.to_act()
        noise = other.integers(0, 9, 4)  # valid actions of the other seat, often illegal ones
        ra = a.step(*moves_for(a, moves))
        rb = b.step(np.where(acting[0], moves, noise), np.where(acting[1], moves, noise))
        for x, y in zip(_fields(ra), _fields(rb), strict=True):
            np.testing.assert_array_equal(x, y)
        obs_a = ra.obs
    np.testing.assert_array_equal(a.illegal_moves, [0, 0])
    np.testing.assert_array_equal(b.illegal_moves, [0, 0])


def _fields(result: StepResult) -> list[np.ndarray]:
    return [*result.obs, *result.final_obs, *result.reward, result.terminated, result.outcome]


# -- scripted games ----------------------------------------------------------------------------


def test_a_scripted_win_and_a_draw_end_with_their_outcomes_and_reset() -> None:
    game = make(TTT, num_envs=2)
    obs = game.reset(seed=0)
    layout = game.layouts[0]
    returns = np.zeros((2, 2))
    for ply in range(9):
        moves = np.array([TTT_WIN[ply] if ply < len(TTT_WIN) else 0, TTT_DRAW[ply]])
        if ply >= len(TTT_WIN):
            moves[0] = first_legal(game, obs)[0]  # copy 0 plays on in its next game
        result = game.step(*moves_for(game, moves))
        returns += np.stack(result.reward)
        obs = result.obs
        if ply == len(TTT_WIN) - 1:  # seat 0 completed its line
            np.testing.assert_array_equal(result.terminated, [True, False])
            assert not result.truncated.any()
            np.testing.assert_array_equal(result.outcome, [WIN_0, ONGOING])
            assert (result.reward[0][0], result.reward[1][0]) == (1.0, -1.0)
            line = result.final_obs[0][0, layout.index("self")]
            np.testing.assert_array_equal(np.flatnonzero(line), [0, 1, 2])
            theirs = result.final_obs[0][0, layout.index("opponent")]
            np.testing.assert_array_equal(np.flatnonzero(theirs), [4, 5])
            seen_by_loser = result.final_obs[1][0, layout.index("opponent")]
            np.testing.assert_array_equal(np.flatnonzero(seen_by_loser), [0, 1, 2])
            # automatic reset: an empty board, seat 0 to move with every square legal
            np.testing.assert_array_equal(result.obs[0][0, :18], 0.0)
            np.testing.assert_array_equal(result.obs[0][0, layout.index("action_mask")], 1.0)
            assert game.to_act()[0][0]
            np.testing.assert_array_equal(result.final_obs[0][1], result.obs[0][1])
        elif ply < 8:
            assert not result.done[1]
    # copy 1 filled the board without a line
    assert result.terminated[1] and result.outcome[1] == TIE
    assert returns[0, 1] == returns[1, 1] == 0.0
    assert result.final_obs[0][1, :18].sum() == 9  # nine marks on the final board
    np.testing.assert_array_equal(result.obs[0][1, :18], 0.0)
    np.testing.assert_array_equal(game.illegal_moves, [0, 0])
    game.close()


def test_an_illegal_move_is_counted_and_loses_the_game() -> None:
    game = make(TTT, num_envs=2)
    game.reset(seed=0)
    game.step(np.array([0, 0]), np.array([0, 0]))  # seat 0 takes square 0 in both copies
    # seat 1 plays square 0 again in copy 0 (illegal), square 4 in copy 1
    result = game.step(np.array([3, 3]), np.array([0, 4]))
    np.testing.assert_array_equal(game.illegal_moves, [0, 1])
    np.testing.assert_array_equal(result.terminated, [True, False])
    np.testing.assert_array_equal(result.outcome, [WIN_0, ONGOING])  # the mover lost
    assert (result.reward[0][0], result.reward[1][0]) == (0.0, -1.0)
    assert game.to_act()[0][0]  # copy 0 was reset: seat 0 to move
    # connect four: a full column
    c4 = make(C4, num_envs=1)
    for _ in range(3):
        c4.step(np.array([0]), np.array([0]))
        c4.step(np.array([0]), np.array([0]))
    result = c4.step(np.array([0]), np.array([0]))
    np.testing.assert_array_equal(c4.illegal_moves, [1, 0])
    assert result.terminated[0] and result.outcome[0] == WIN_1
    c4.close()


def test_same_seed_same_games() -> None:
    def play(seed: int) -> list[np.ndarray]:
        game, rng = make(C4, num_envs=3, seed=None), np.random.default_rng(4)
        obs = game.reset(seed=seed)
        seen = [*obs]
        for _ in range(60):  # several games per copy
            result = game.step(*random_legal(game, obs, rng))
            obs = result.obs
            seen += [*result.obs, *result.final_obs, *result.reward, result.outcome]
        game.close()
        return seen

    for x, y in zip(play(3), play(3), strict=True):
        np.testing.assert_array_equal(x, y)


# -- check_game --------------------------------------------------------------------------------


@pytest.mark.parametrize("path", [C4, TTT], ids=["connect_four", "tictactoe"])
def test_classic_games_pass_check_game(path: str) -> None:
    check_game(make(path, num_envs=4))


def test_go_passes_check_game_with_its_planes_and_mask() -> None:
    game = games.make(
        {"id": "pettingzoo.classic.go_v6:env", "kwargs": {"board_size": 9}, "trust": True},
        num_envs=4,
    )
    # 9 x 9 x 17 planes (stone history and the colour to play), then 82 legal-move entries.
    assert game.layouts[0].names == (*(f"plane_{k}" for k in range(17)), "action_mask")
    assert game.observation_spaces[0].shape == (9 * 9 * 17 + 82,)
    check_game(game, steps=300)


# -- hand-made AEC environments ----------------------------------------------------------------


class Race(AECEnv):
    """Two agents take turns adding 1 or 2 to a counter that starts at a seeded 0, 1 or 2;
    the one who brings it to 6 or more wins. Observations: (counter, the observer's seat).

    ``obs_space`` replaces the observation space (a Dict of observation and action_mask gets a
    mask, 1s for the mover); ``agents`` the agents; ``fail`` a method that raises.
    """

    metadata = {"name": "race", "is_parallelizable": False}  # noqa: RUF012 - PettingZoo's API

    def __init__(
        self,
        obs_space: spaces.Space | None = None,
        agents: tuple[str, ...] = ("a", "b"),
        fail: str | None = None,
    ) -> None:
        super().__init__()
        self.possible_agents = list(agents)
        self._obs_space = obs_space or spaces.Box(0.0, 10.0, (2,), np.float32)
        self.fail = fail

    def observation_space(self, agent: str) -> spaces.Space:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Space:
        return spaces.Discrete(2)

    def reset(self, seed: int | None = None, options: dict | None = None) -> None:
        if self.fail == "reset":
            raise RuntimeError("no reset today")
        self.count = int(np.random.default_rng(seed).integers(0, 3))
        self.agents = list(self.possible_agents)
        self.rewards = dict.fromkeys(self.agents, 0.0)
        self._cumulative_rewards = dict.fromkeys(self.agents, 0.0)
        self.terminations = dict.fromkeys(self.agents, False)
        self.truncations = dict.fromkeys(self.agents, False)
        self.infos = {a: {} for a in self.agents}
        self.agent_selection = self.agents[0]

    def observe(self, agent: str) -> Any:
        seat = self.possible_agents.index(agent)
        space = self._obs_space
        if isinstance(space, spaces.Dict):
            mask = np.full(2, agent == self.agent_selection, np.int8)
            return {"observation": np.array([self.count, seat], np.float32), "action_mask": mask}
        if len(space.shape) == 3:  # plane k holds k + the counter
            planes = [np.full(space.shape[:2], k + self.count) for k in range(space.shape[2])]
            return np.stack(planes, axis=2).astype(np.float32)
        return np.array([self.count, seat], np.float32)

    def step(self, action: int) -> None:
        if self.fail == "step":
            raise ValueError("the counter jammed")
        mover = self.agent_selection
        other = self.agents[1 - self.agents.index(mover)]
        self.count += int(action) + 1
        self.rewards = dict.fromkeys(self.agents, 0.0)
        if self.count >= 6:
            self.rewards[mover], self.rewards[other] = 1.0, -1.0
            self.terminations = dict.fromkeys(self.agents, True)
        self.agent_selection = other


def race(num_envs: int = 2, **kwargs: Any) -> PettingZooTurnGame:
    return PettingZooTurnGame(lambda: Race(**kwargs), num_envs=num_envs, name="race")


def test_a_small_turn_game_without_masks() -> None:
    game = race(num_envs=3)
    assert game.symmetric and game.layouts[0].names == ("observation",)
    obs = game.reset(seed=1)
    again = race(num_envs=3).reset(seed=1)
    np.testing.assert_array_equal(obs[0], again[0])
    starts = {tuple(race(num_envs=3).reset(seed=s)[0][:, 0]) for s in range(6)}
    assert len(starts) > 1  # each copy's episodes are seeded from (seed, i)
    check_game(race(num_envs=3), random_starts=True)


def test_boards_of_other_packages_have_numbered_planes() -> None:
    game = race(obs_space=spaces.Box(0.0, 10.0, (2, 2, 3), np.float32))
    assert game.layouts[0].names == ("plane_0", "plane_1", "plane_2")
    obs = game.reset(seed=0)
    count = obs[0][0, 0]
    for k in range(3):
        np.testing.assert_array_equal(obs[0][0, game.layouts[0].index(f"plane_{k}")], k + count)


def test_a_masked_observation_and_user_slices() -> None:
    masked = spaces.Dict(
        {
            "observation": spaces.Box(0.0, 10.0, (2,), np.float32),
            "action_mask": spaces.Box(0, 1, (2,), np.int8),
        }
    )
    game = race(obs_space=masked)
    assert game.layouts[0].names == ("observation", "action_mask")
    named = PettingZooTurnGame(
        lambda: Race(obs_space=masked), 2, obs_slices={"counter": (0, 1)}, name="race"
    )
    # the user's names replace the automatic ones; the action mask stays for the policies
    assert named.layouts[1].names == ("counter", "action_mask")
    assert named.layouts[1].index("action_mask") == slice(2, 4)
    obs = named.reset(seed=0)
    np.testing.assert_array_equal(obs[0][:, 2:], 1.0)
    np.testing.assert_array_equal(obs[1][:, 2:], 0.0)
    check_game(named)


@pytest.mark.parametrize(
    ("space", "message"),
    [
        (
            spaces.Dict(
                {
                    "observation": spaces.Box(0.0, 1.0, (2,), np.float32),
                    "legal": spaces.Box(0, 1, (2,), np.int8),
                }
            ),
            "Dict observation space with the keys 'legal', 'observation'",
        ),
        (
            spaces.Dict(
                {
                    "observation": spaces.Box(0.0, 1.0, (2,), np.float32),
                    "action_mask": spaces.Box(0, 1, (5,), np.int8),
                }
            ),
            r"action_mask space .* must be a Box or MultiBinary of shape \(2,\)",
        ),
        (spaces.Box(0.0, 1.0, (200, 100), np.float32), "20,000 features"),
    ],
    ids=["unexpected-keys", "mask-size", "too-big"],
)
def test_unsupported_observation_spaces_are_refused(space: spaces.Space, message: str) -> None:
    with pytest.raises(GameError, match=message):
        race(obs_space=space)


def test_more_than_two_agents_are_refused() -> None:
    with pytest.raises(GameError, match=r"exactly two agents.*has 3"):
        race(agents=("a", "b", "c"))


@pytest.mark.parametrize(
    ("fail", "message"),
    [
        ("reset", r"external game 'race': the environment's reset\(\) raised RuntimeError"),
        ("step", r"external game 'race': the environment's step\(\) raised ValueError"),
    ],
)
def test_environment_errors_become_game_errors(fail: str, message: str) -> None:
    game = race(fail=fail)
    with pytest.raises(GameError, match=message):
        game.reset(seed=0)
        game.step(np.zeros(2, np.int64), np.zeros(2, np.int64))


def test_steps_and_to_act_before_reset_are_refused() -> None:
    game = race()
    with pytest.raises(GameError, match="before reset"):
        game.to_act()
    with pytest.raises(GameError, match="before reset"):
        game.step(np.zeros(2, np.int64), np.zeros(2, np.int64))


class SwappedTurns(PettingZooTurnGame):
    """Says the wrong seat is to move."""

    def to_act(self) -> tuple[np.ndarray, np.ndarray]:
        acting0, acting1 = super().to_act()
        return acting1, acting0


class BothAct(PettingZooTurnGame):
    def to_act(self) -> tuple[np.ndarray, np.ndarray]:
        acting0, _ = super().to_act()
        return acting0, acting0.copy()


@pytest.mark.parametrize(
    ("cls", "message"),
    [
        (SwappedTurns, "changing the action of the seat that to_act.* does not act changed obs"),
        (BothAct, r"reset\(\), env 0: to_act\(\) says both seats act; .* exactly one seat acts"),
    ],
)
def test_check_game_catches_wrong_turns(cls: type, message: str) -> None:
    with pytest.raises(GameCheckError, match=message):
        check_game(cls(Race, num_envs=2, name="race"))


# -- the dispatch ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "path", ["pettingzoo.classic.rps_v2:parallel_env", "pettingzoo.classic.rps_v2:env"]
)
def test_parallel_and_parallelizable_games_keep_the_parallel_adapter(path: str) -> None:
    game = make(path)
    assert type(game) is PettingZooGame
    assert game.turn_based is False and game.to_act() is None
    assert game.observation_spaces[0].shape == (4,)  # Discrete(4), one-hot encoded
    assert "turn_based" not in game.describe()


def test_from_import_path_builds_the_first_copy_once() -> None:
    built = []

    def counting(**kwargs: Any) -> AECEnv:
        from pettingzoo.classic import tictactoe_v3

        built.append(kwargs)
        return tictactoe_v3.env(**kwargs)

    import sys

    module = sys.modules[__name__]
    module.counting_factory = counting  # type: ignore[attr-defined]
    try:
        game = PettingZooGame.from_import_path(f"{__name__}:counting_factory", num_envs=3)
    finally:
        del module.counting_factory  # type: ignore[attr-defined]
    assert isinstance(game, PettingZooTurnGame) and len(built) == 3
    game.close()
