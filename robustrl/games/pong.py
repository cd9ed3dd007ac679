"""Continuous two-paddle pong, vectorized over N environments in numpy.

The table spans x in [-1, 1] and y in [-1, 1]; seat 0 defends the left goal line (x = -1) and
seat 1 the right one (x = +1). Each paddle is a vertical segment of half-length ``PADDLE_HALF``
that moves in two dimensions inside its own zone near its goal line. A round is one episode:

* a player wins when the ball crosses the opponent's goal line (the opponent missed it), or when
  the opponent touches the ball twice in a row (a fault: chasing the ball after hitting it);
* a round that reaches ``max_steps`` is a tie; it terminates the episode like a win (the time
  limit is a rule of the game, and the observation shows the time left).

Skill matters because a return depends on how the paddle meets the ball: the offset of the hit
from the paddle's centre sets the outgoing angle (up to 60 degrees), the paddle's vertical motion
adds spin, and moving forward into the ball adds speed. A fast, steep return outruns a paddle
that only follows the ball, so a player can be out-played; a player that does not follow the ball
at all loses almost every round.

Observations (13 features per seat, float32) are in the seat's own mirrored frame, where the
seat's own goal line is on the left: own paddle (x, y, vx, vy), opponent paddle (x, y, vx, vy),
ball (x, y, vx, vy), time left in [0, 1]. Velocities are scaled by ``VELOCITY_SCALE`` so every
feature is of order one. Actions are 2-dim in [-1, 1]: the paddle's target velocity (forward,
up) as a fraction of its top speed; the paddle reaches it with some inertia.

Rewards are +1 for the winner and -1 for the loser at the end of a round, 0 for both on a tie.
With ``shaping > 0`` a player also gets ``+shaping`` each time it returns the ball (off by default:
the shaped game is easier to learn but its optimum differs from winning rounds).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from robustrl.errors import GameError
from robustrl.games import options
from robustrl.games.base import ONGOING, TIE, WIN_0, WIN_1, Game, ObsLayout, StepResult
from robustrl.games.options import MAX_EPISODE_STEPS

PADDLE_HALF = 0.15  # half-length of a paddle
BALL_RADIUS = 0.02
HOME_X = 0.9  # |x| of a paddle's starting position
ZONE_INNER = 0.6  # a paddle may not come closer to the centre line than this |x|
ZONE_OUTER = 0.98  # ... nor closer to its goal line than this |x|
PADDLE_SPEED = 0.027  # top paddle speed per step, each axis
PADDLE_RESPONSE = 0.5  # share of the gap to the target velocity closed per step (inertia)
SERVE_SPEED = 0.03  # ball speed per step at the serve
MAX_BALL_SPEED = 0.07
SPEEDUP_PER_HIT = 1.04
PUSH = 0.6  # speed added per unit of forward paddle velocity at the hit
SPIN = 0.3  # share of the paddle's vertical velocity passed to the ball
MAX_ANGLE = np.deg2rad(60.0)
SERVE_ANGLE = np.deg2rad(30.0)
VELOCITY_SCALE = 25.0  # observation scale of velocities (1 / 0.04)

OBS_SIZE = 13


class Pong(Game):
    """N environments of continuous two-paddle pong (see the module docstring for the rules)."""

    id = "pong"
    seat_names = ("player_0", "player_1")
    symmetric = True

    def __init__(self, num_envs: int = 1, max_steps: int = 400, shaping: float = 0.0) -> None:
        super().__init__(num_envs)
        self.max_steps = options.integer("pong", "max_steps", max_steps, 1, MAX_EPISODE_STEPS)
        self.shaping = options.number("pong", "shaping", shaping, 0.0, 1e3)
        high = np.full(OBS_SIZE, np.inf, dtype=np.float32)
        obs_space = spaces.Box(-high, high, dtype=np.float32)
        act_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_spaces = (obs_space, obs_space)
        self.action_spaces = (act_space, act_space)
        layout = ObsLayout.from_sizes(self=4, opponent=4, ball=4, time=1)
        self.layouts = (layout, layout)
        n = self.num_envs
        # World-frame state; axis 0 of the paddle arrays is the seat.
        self.pad_x = np.zeros((2, n))
        self.pad_y = np.zeros((2, n))
        self.pad_vx = np.zeros((2, n))
        self.pad_vy = np.zeros((2, n))
        self.ball = np.zeros((4, n))  # x, y, vx, vy
        self.t = np.zeros(n, dtype=np.int64)
        self.last_hitter = np.full(n, -1, dtype=np.int64)
        self.receiver = np.zeros(n, dtype=np.int64)  # who receives the next serve
        self._rng = np.random.default_rng()
        # Seat s's own goal line is at x = _side[s]; "forward" for s is -_side[s].
        self._side = np.array([-1.0, 1.0])[:, None]

    # -- episodes --------------------------------------------------------------------------

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Start a round in every environment; the first receiver of each env is random."""
        self._rng = np.random.default_rng(seed)
        self.receiver[:] = self._rng.integers(0, 2, self.num_envs)
        everyone = np.ones(self.num_envs, dtype=bool)
        self._serve(everyone, alternate=False)
        return self._observe()

    def _serve(self, envs: np.ndarray, alternate: bool = True) -> None:
        """Reset the rounds of the masked envs; the serve goes to the other player each round."""
        k = int(envs.sum())
        if k == 0:
            return
        rng = self._rng
        if alternate:
            self.receiver[envs] = 1 - self.receiver[envs]
        self.pad_x[:, envs] = self._side * HOME_X
        self.pad_y[:, envs] = rng.uniform(-0.1, 0.1, (2, k))
        self.pad_vx[:, envs] = 0.0
        self.pad_vy[:, envs] = 0.0
        angle = rng.uniform(-SERVE_ANGLE, SERVE_ANGLE, k)
        toward = np.where(self.receiver[envs] == 0, -1.0, 1.0)
        self.ball[0, envs] = 0.0
        self.ball[1, envs] = rng.uniform(-0.5, 0.5, k)
        self.ball[2, envs] = toward * SERVE_SPEED * np.cos(angle)
        self.ball[3, envs] = SERVE_SPEED * np.sin(angle)
        self.t[envs] = 0
        self.last_hitter[envs] = -1

    # -- dynamics --------------------------------------------------------------------------

    def _step(self, action0: np.ndarray, action1: np.ndarray) -> StepResult:
        n = self.num_envs
        # Actions are (forward, up) in each seat's frame; forward is -side in the world.
        forward = np.stack([action0[:, 0], action1[:, 0]]) * (-self._side)
        up = np.stack([action0[:, 1], action1[:, 1]])
        prev_px, prev_py = self.pad_x.copy(), self.pad_y.copy()
        self.pad_vx += PADDLE_RESPONSE * (forward * PADDLE_SPEED - self.pad_vx)
        self.pad_vy += PADDLE_RESPONSE * (up * PADDLE_SPEED - self.pad_vy)
        self.pad_x += self.pad_vx
        self.pad_y += self.pad_vy
        # Keep each paddle in its zone; a paddle that hits the zone's edge stops on that axis.
        inner, outer = self._side * ZONE_INNER, self._side * ZONE_OUTER
        lo, hi = np.minimum(inner, outer), np.maximum(inner, outer)
        clipped_x = np.minimum(np.maximum(self.pad_x, lo), hi)  # np.clip, without its wrappers
        self.pad_vx[clipped_x != self.pad_x] = 0.0
        self.pad_x = clipped_x
        clipped_y = np.minimum(np.maximum(self.pad_y, -1.0 + PADDLE_HALF), 1.0 - PADDLE_HALF)
        self.pad_vy[clipped_y != self.pad_y] = 0.0
        self.pad_y = clipped_y

        bx0, by0 = self.ball[0].copy(), self.ball[1].copy()
        self.ball[0] += self.ball[2]
        self.ball[1] += self.ball[3]
        # Bounce off the side walls.
        over = np.abs(self.ball[1]) > 1.0 - BALL_RADIUS
        if over.any():
            limit = np.sign(self.ball[1][over]) * (1.0 - BALL_RADIUS)
            self.ball[1][over] = 2.0 * limit - self.ball[1][over]
            self.ball[3][over] *= -1.0

        reward0 = np.zeros(n, dtype=np.float32)
        reward1 = np.zeros(n, dtype=np.float32)
        outcome = np.full(n, ONGOING, dtype=np.int8)
        # A paddle touches the ball when the ball passes from the field side of the paddle's
        # plane to its goal side during the step (relative motion, so a paddle running into the
        # ball counts too) within reach of the paddle's segment.
        for seat in (0, 1):
            side = -1.0 if seat == 0 else 1.0
            rel0 = (bx0 - prev_px[seat]) * side
            rel1 = (self.ball[0] - self.pad_x[seat]) * side
            crossing = (rel0 <= 0.0) & (rel1 > 0.0)
            if not crossing.any():
                continue
            frac = np.where(crossing, -rel0 / np.where(crossing, rel1 - rel0, 1.0), 0.0)
            ball_y = by0 + frac * (self.ball[1] - by0)
            pad_y = prev_py[seat] + frac * (self.pad_y[seat] - prev_py[seat])
            offset = (ball_y - pad_y) / (PADDLE_HALF + BALL_RADIUS)
            touch = crossing & (np.abs(offset) <= 1.0) & (outcome == ONGOING)
            if not touch.any():
                continue
            fault = touch & (self.last_hitter == seat)
            if fault.any():
                outcome[fault] = WIN_1 if seat == 0 else WIN_0
            hit = touch & ~fault
            if hit.any():
                self._return_ball(hit, seat, offset, ball_y)
                if self.shaping:
                    (reward0 if seat == 0 else reward1)[hit] += self.shaping

        # A ball past a goal line ends the round for the defender of that line.
        live = outcome == ONGOING
        outcome[live & (self.ball[0] < -1.0)] = WIN_1
        outcome[live & (self.ball[0] > 1.0)] = WIN_0

        # A round that reaches max_steps is a tie: a rule of the game (the observation shows the
        # time left), so it terminates the episode and learners do not bootstrap past it.
        self.t += 1
        outcome[(outcome == ONGOING) & (self.t >= self.max_steps)] = TIE
        terminated = outcome != ONGOING
        truncated = np.zeros(n, dtype=bool)
        reward0[outcome == WIN_0] += 1.0
        reward0[outcome == WIN_1] -= 1.0
        reward1[outcome == WIN_1] += 1.0
        reward1[outcome == WIN_0] -= 1.0

        done = terminated
        if done.any():
            final = self._observe()
            self._serve(done)
            obs = self._observe()
        else:
            obs = self._observe()
            final = obs
        return StepResult(obs, (reward0, reward1), terminated, truncated, outcome, final)

    def _return_ball(
        self, hit: np.ndarray, seat: int, offset: np.ndarray, ball_y: np.ndarray
    ) -> None:
        """Send the ball back from ``seat``'s paddle: angle from the offset, speed from the push."""
        side = -1.0 if seat == 0 else 1.0
        speed = np.hypot(self.ball[2][hit], self.ball[3][hit]) * SPEEDUP_PER_HIT
        push = np.maximum(self.pad_vx[seat][hit] * -side, 0.0) / PADDLE_SPEED
        speed = np.minimum(speed + PUSH * push * SERVE_SPEED, MAX_BALL_SPEED)
        angle = np.clip(offset[hit], -1.0, 1.0) * MAX_ANGLE
        vy = speed * np.sin(angle) + SPIN * self.pad_vy[seat][hit]
        vy = np.clip(vy, -MAX_BALL_SPEED * np.sin(MAX_ANGLE), MAX_BALL_SPEED * np.sin(MAX_ANGLE))
        vx = np.sqrt(np.maximum(speed**2 - vy**2, (0.3 * speed) ** 2))
        self.ball[2][hit] = -side * vx
        self.ball[3][hit] = vy
        # Put the ball back on the field side of the paddle so it cannot tunnel through it.
        self.ball[0][hit] = self.pad_x[seat][hit] - side * 1e-6
        self.ball[1][hit] = ball_y[hit]
        self.last_hitter[hit] = seat

    # -- observations ----------------------------------------------------------------------

    def _observe(self) -> tuple[np.ndarray, np.ndarray]:
        # Both seats' features are computed in float64 as (2, 13, N) rows, then cast once to
        # float32 (N, 13) each: the same numbers as stacking the 13 columns, with fewer calls.
        v = VELOCITY_SCALE
        rows = np.empty((2, OBS_SIZE, self.num_envs))
        own, other = rows[0], rows[1]
        own[0:8:4], own[1:8:4] = self.pad_x, self.pad_y  # own paddle at 0.., opponent at 4..
        np.multiply(self.pad_vx, v, out=own[2:8:4])
        np.multiply(self.pad_vy, v, out=own[3:8:4])
        own[8:10] = self.ball[0:2]
        np.multiply(self.ball[2:4], v, out=own[10:12])
        own[12] = 1.0 - self.t / self.max_steps
        # Seat 1's frame mirrors x so that its own goal line is on the left, like seat 0's.
        other[0:4], other[4:8], other[8:] = own[4:8], own[0:4], own[8:]
        other[0:12:2] *= -1.0  # x and vx of both paddles and the ball
        obs = np.ascontiguousarray(rows.transpose(0, 2, 1), dtype=np.float32)
        return obs[0], obs[1]

    # -- rendering -------------------------------------------------------------------------

    def render(self, env_index: int = 0, width: int = 240, height: int = 240) -> np.ndarray:
        """An RGB image of one environment: paddles (seat 0 blue, seat 1 orange) and the ball."""
        if not 0 <= env_index < self.num_envs:
            raise GameError(f"pong: env_index must lie in [0, {self.num_envs}), got {env_index}")
        image = np.zeros((height, width, 3), dtype=np.uint8)
        image[:] = (18, 24, 38)
        image[:, width // 2] = (70, 80, 100)
        image[:, [0, -1]] = (200, 60, 60)  # goal lines

        def to_px(x: float, y: float) -> tuple[int, int]:
            col = round((x + 1.0) / 2.0 * (width - 1))
            row = round((1.0 - (y + 1.0) / 2.0) * (height - 1))
            return row, col

        colors = ((80, 160, 255), (255, 150, 60))
        for seat in (0, 1):
            x, y = self.pad_x[seat, env_index], self.pad_y[seat, env_index]
            top, col = to_px(x, y + PADDLE_HALF)
            bottom, _ = to_px(x, y - PADDLE_HALF)
            image[max(top, 0) : bottom + 1, max(col - 2, 0) : col + 3] = colors[seat]
        row, col = to_px(self.ball[0, env_index], self.ball[1, env_index])
        r = max(2, int(BALL_RADIUS / 2.0 * width))
        image[max(row - r, 0) : row + r + 1, max(col - r, 0) : col + r + 1] = (240, 240, 240)
        return image
