"""One network from a mixture policy: policy distillation (Rusu et al. 2016).

A mixture policy (:mod:`robustrl.policies.mixture`) plays one member a whole episode. PSRO
ships one when ``ship: mixture``; with ``ship: distilled`` it ships a single network that
imitates it instead, which deploys like any other policy (no draw per episode, one forward
pass). Distillation has two steps:

1. **Play.** The mixture plays the victim's seat against the round's training opponents (an
   :class:`~robustrl.rl.opponents.OpponentPool`, drawn per episode), for ``steps`` victim
   steps. Each environment draws a member per episode with the mixture's weights and plays it
   as the victim plays (``deterministic``); every step records the observation and that
   member's action distribution. Steps where the victim's seat is not to move (a turn-based
   game's all-zero legal-move mask) are left out: the game ignores what it plays there.
2. **Fit.** The student (a copy of the heaviest member: its normalizer, critic and
   architecture) learns its actor tower (and, for Box actions, its log-std) by minimizing the
   mean KL(member || student) over the recorded steps with Adam. At a state the minimizer is
   the members' average distribution weighted by how often each reaches that state: the
   mixture's own behaviour there, as one memoryless policy can hold it (exactly, for discrete
   actions; by moment matching, for a diagonal Gaussian).

The normalizer's statistics are not changed (they are buffers, moved only by ``update``); the
critic is the heaviest member's, for a later round's retraining to start from.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from robustrl.games.base import Game
from robustrl.policies.actor_critic import ActorCritic
from robustrl.results import DistillRecord
from robustrl.rl.opponents import OpponentPool

#: Samples per gradient step of the fit.
BATCH_SIZE = 512
LEARNING_RATE = 1e-3


@dataclass
class _Data:
    obs: torch.Tensor
    #: The recorded member's head output: logits (discrete) or mean action (Box).
    head: torch.Tensor
    #: Box actions: the member's log-std per sample; None for discrete.
    log_std: torch.Tensor | None


def _check(members: Sequence[ActorCritic], weights: Sequence[float]) -> np.ndarray:
    if not members or len(members) != len(weights):
        raise ValueError("distillation needs one weight per member, and at least one member")
    w = np.asarray(weights, dtype=np.float64)
    if (w < 0).any() or not np.isfinite(w).all() or w.sum() <= 0:
        raise ValueError("mixture weights must be finite, non-negative and not all zero")
    discrete = {m.is_discrete for m in members}
    sizes = {m.arch.action.size for m in members}
    if len(discrete) != 1 or len(sizes) != 1:
        raise ValueError("a mixture's members must share one action space to be distilled")
    return w / w.sum()


def _to_move(member: ActorCritic, x: torch.Tensor) -> torch.Tensor:
    """Rows where the seat is to move: a masked policy's rows with a legal move (all rows
    otherwise)."""
    if member.mask_slice is None:
        return torch.ones(len(x), dtype=torch.bool)
    return x[:, member.mask_slice].sum(-1) > 0.5


@torch.no_grad()
def collect(
    game: Game,
    seat: int,
    members: Sequence[ActorCritic],
    weights: Sequence[float],
    opponents: OpponentPool,
    steps: int,
    seed: int,
    deterministic: bool,
) -> _Data:
    """``steps`` victim steps (those where it is to move) of the mixture against
    ``opponents``, each with the playing member's action distribution."""
    if steps < 1:
        raise ValueError("distillation needs at least one step of play")
    probs = _check(members, weights)
    rng = np.random.default_rng(seed)
    n = game.num_envs
    assignment = rng.choice(len(members), size=n, p=probs)
    obs_parts: list[torch.Tensor] = []
    head_parts: list[torch.Tensor] = []
    std_parts: list[torch.Tensor] = []
    kept = 0
    obs = game.reset(seed)
    opponents.forget()  # a new game: a recurrent opponent starts from an empty memory
    discrete = members[0].is_discrete
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        rounds = 0
        while kept < steps:
            # Bounded: a game that never hands the victim a move would otherwise loop forever.
            rounds += 1
            if rounds > 1000 * steps:
                raise ValueError(
                    f"the victim's seat was to move on only {kept} of the {steps} steps asked for"
                )
            x = torch.as_tensor(np.asarray(obs[seat], dtype=np.float32))
            actions: torch.Tensor | None = None
            for index in np.unique(assignment):
                rows = torch.as_tensor(np.flatnonzero(assignment == index))
                member = members[int(index)]
                xs = x[rows]
                head = member.head(xs)
                if discrete:
                    dist = torch.distributions.Categorical(logits=head)
                    act = head.argmax(-1) if deterministic else dist.sample()
                else:
                    std = member.log_std.exp().expand_as(head)
                    act = head if deterministic else torch.normal(head, std)
                if actions is None:
                    actions = torch.zeros((n, *act.shape[1:]), dtype=act.dtype)
                actions[rows] = act
                moving = _to_move(member, xs)
                obs_parts.append(xs[moving])
                head_parts.append(head[moving])
                if not discrete:
                    std_parts.append(member.log_std.expand_as(head)[moving])
                kept += int(moving.sum())
            assert actions is not None
            mine = actions.numpy().astype(np.int64 if discrete else np.float32)
            theirs = opponents.act(obs[1 - seat])
            result = game.step(*((mine, theirs) if seat == 0 else (theirs, mine)))
            done = np.asarray(result.done, dtype=bool)
            if done.any():
                assignment[done] = rng.choice(len(members), size=int(done.sum()), p=probs)
            opponents.episodes_ended(done)
            obs = result.obs
    return _Data(
        obs=torch.cat(obs_parts)[:steps],
        head=torch.cat(head_parts)[:steps],
        log_std=torch.cat(std_parts)[:steps] if std_parts else None,
    )


def _kl(student: ActorCritic, data: _Data, rows: torch.Tensor) -> torch.Tensor:
    """Per-sample KL(member || student) on ``rows`` of ``data``."""
    out = student.head(data.obs[rows])
    target = data.head[rows]
    if student.is_discrete:
        logp_t = torch.log_softmax(target, -1)
        logp_s = torch.log_softmax(out, -1)
        return (logp_t.exp() * (logp_t - logp_s)).sum(-1)
    assert data.log_std is not None
    log_t = data.log_std[rows]
    log_s = student.log_std.expand_as(out)
    var_t, var_s = (2 * log_t).exp(), (2 * log_s).exp()
    per_dim = log_s - log_t + (var_t + (target - out) ** 2) / (2 * var_s) - 0.5
    return per_dim.sum(-1)


@torch.no_grad()
def _mean_kl(student: ActorCritic, data: _Data) -> float:
    rows = torch.arange(len(data.obs))
    total = 0.0
    for chunk in rows.split(8192):
        total += float(_kl(student, data, chunk).sum())
    return total / max(1, len(data.obs))


@torch.no_grad()
def _agreement(student: ActorCritic, data: _Data) -> float:
    out = student.head(data.obs)
    if student.is_discrete:
        return float((out.argmax(-1) == data.head.argmax(-1)).float().mean())
    scale = data.head.abs().mean().clamp_min(1e-8)
    return float(1.0 - (out - data.head).abs().mean() / scale)


def fit(student: ActorCritic, data: _Data, epochs: int, seed: int) -> tuple[float, float]:
    """Fit ``student``'s actor (and log-std) to ``data``; the mean KL before and after."""
    if epochs < 1:
        raise ValueError("distillation needs at least one epoch")
    params = list(student.actor.parameters())
    if not student.is_discrete:
        params.append(student.log_std)
    optimizer = torch.optim.Adam(params, lr=LEARNING_RATE)
    before = _mean_kl(student, data)
    generator = torch.Generator().manual_seed(seed)
    n = len(data.obs)
    for _ in range(epochs):
        order = torch.randperm(n, generator=generator)
        for rows in order.split(BATCH_SIZE):
            loss = _kl(student, data, rows).mean()
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
    return before, _mean_kl(student, data)


def distill_mixture(
    members: Sequence[ActorCritic],
    weights: Sequence[float],
    game: Game,
    seat: int,
    opponents: OpponentPool,
    steps: int,
    epochs: int,
    seed: int,
    deterministic: bool,
) -> tuple[ActorCritic, DistillRecord]:
    """One network imitating the mixture of ``members`` with ``weights`` (module docstring):
    a copy of the heaviest member, fitted on ``steps`` victim steps of play against
    ``opponents`` for ``epochs`` passes."""
    start = time.perf_counter()
    data = collect(game, seat, members, weights, opponents, steps, seed, deterministic)
    student = copy.deepcopy(members[int(np.argmax(weights))])  # the first of equal weights
    student.train()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        before, after = fit(student, data, epochs, seed)
    student.eval()
    return student, DistillRecord(
        samples=len(data.obs),
        epochs=epochs,
        kl_before=round(before, 6),
        kl_after=round(after, 6),
        agreement=round(_agreement(student, data), 4),
        wall_s=round(time.perf_counter() - start, 2),
    )
