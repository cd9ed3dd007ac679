"""Opponent pools: each environment draws its opponent for the next episode from a pool."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from robustrl.policies.actor import Actor, episodes_ended, forget, reseed_each
from robustrl.policies.actor_critic import ACTIVATIONS, ActorCritic
from robustrl.policies.normalizer import RunningNorm


class EnsembleActor:
    """Several ActorCritics of one architecture evaluated in a single batched pass.

    Row i of a batch is acted on by member ``index[i]``: the weights are gathered per row and
    applied with batched matrix products, so a pool of 20 self-play snapshots costs about as
    much as one policy instead of 20 separate small forward passes.
    """

    def __init__(self, models: Sequence[ActorCritic]) -> None:
        arch = models[0].arch
        if any(m.arch != arch for m in models) or arch.action.kind != "box":
            raise ValueError("an ensemble needs Box policies of one architecture")
        self.activation = ACTIVATIONS[arch.activation]()
        linears = [
            [layer for layer in m.actor if isinstance(layer, torch.nn.Linear)] for m in models
        ]
        self.weights = [
            torch.stack([ls[i].weight.detach() for ls in linears]) for i in range(len(linears[0]))
        ]
        self.biases = [
            torch.stack([ls[i].bias.detach() for ls in linears]) for i in range(len(linears[0]))
        ]
        self.log_std = torch.stack([m.log_std.detach() for m in models])
        self.normalize = arch.normalize_obs
        if self.normalize:
            norms: list[RunningNorm] = []
            for m in models:
                assert isinstance(m.normalizer, RunningNorm)  # normalize_obs: a RunningNorm
                norms.append(m.normalizer)
            self.mean = torch.stack([n.mean.float() for n in norms])
            # Each member's own std (its epsilon and variance floor: imported zoo agents differ).
            self.std = torch.stack([n.statistics(torch.float32)[1] for n in norms])
            self.clip = norms[0].clip

    @torch.inference_mode()
    def act_rows(self, obs: np.ndarray, index: np.ndarray, deterministic: bool) -> np.ndarray:
        """Actions of member ``index[i]`` for ``obs[i]``."""
        idx = torch.as_tensor(index)
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        if self.normalize:
            x = torch.clamp((x - self.mean[idx]) / self.std[idx], -self.clip, self.clip)
        x = x.unsqueeze(1)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(b[idx].unsqueeze(1), x, w[idx].transpose(1, 2))
            if i < last:
                x = self.activation(x)
        mean = x.squeeze(1)
        if deterministic:
            return mean.numpy()
        return (mean + self.log_std[idx].exp() * torch.randn_like(mean)).numpy()


@dataclass
class PoolMember:
    """One opponent of a pool, its draw weight and whether it plays its mean action.

    Members that share an :class:`EnsembleActor` (``ensemble``, at ``ensemble_index``) are
    evaluated together in one batched pass.
    """

    name: str
    actor: Actor | None
    weight: float = 1.0
    deterministic: bool = False
    ensemble: EnsembleActor | None = None
    ensemble_index: int = 0


class OpponentPool:
    """Opponents for the other seat; environment i plays ``members[assignment[i]]``.

    Assignments are drawn when an episode starts (:meth:`episodes_ended`), so an episode is
    played against one opponent from start to end (the defense mixes adversarial and regular
    episodes this way); only :meth:`set_members` and :meth:`reseed` redraw every environment at
    once, and the trainer reseeds only where it also resets the game.
    """

    def __init__(self, members: Sequence[PoolMember], num_envs: int, seed: int = 0) -> None:
        if not members:
            raise ValueError("an opponent pool needs at least one member")
        self.num_envs = num_envs
        self.rng = np.random.default_rng(seed)
        self.set_members(members)

    def set_members(self, members: Sequence[PoolMember]) -> None:
        """Replace the pool (self-play grows it); every environment draws a new opponent now.

        Episodes in progress go on against their new opponent.
        """
        if not members:
            raise ValueError("an opponent pool needs at least one member")
        weights = np.array([m.weight for m in members], dtype=np.float64)
        if (weights < 0).any() or weights.sum() <= 0:
            raise ValueError("pool weights must be non-negative and not all zero")
        self.members = list(members)
        self.probs = weights / weights.sum()
        self.assignment = self._draw(self.num_envs)

    def reseed(self, seed: int) -> None:
        """Restart the draws from ``seed`` and draw a fresh opponent for every environment; a
        member that draws on its own (a mixture) restarts its draws from a seed derived from
        ``seed`` and its place in the pool, so a resumed run draws what an uninterrupted one
        does."""
        self.rng = np.random.default_rng(seed)
        self.assignment = self._draw(self.num_envs)
        reseed_each([member.actor for member in self.members], seed)
        self.forget()  # the trainer reset the game

    def forget(self) -> None:
        """The game was reset: recurrent members zero their memory (the draws stay)."""
        for member in self.members:
            forget(member.actor)

    def _draw(self, k: int) -> np.ndarray:
        if len(self.members) == 1:
            return np.zeros(k, dtype=np.int64)
        return self.rng.choice(len(self.members), size=k, p=self.probs)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions of every environment's current opponent."""
        if len(self.members) == 1 and self.members[0].ensemble is None:
            member = self.members[0]
            assert member.actor is not None  # a member without an ensemble has an actor
            return member.actor.act(obs, deterministic=member.deterministic)
        out: np.ndarray | None = None
        ensembles: dict[int, list[int]] = {}
        for index in np.unique(self.assignment):
            member = self.members[index]
            if member.ensemble is not None:
                ensembles.setdefault(id(member.ensemble), []).append(int(index))
                continue
            rows = np.flatnonzero(self.assignment == index)
            assert member.actor is not None  # a member without an ensemble has an actor
            if getattr(member.actor, "per_episode", False):
                # A mixture or a recurrent policy keeps state per environment, so it sees every
                # environment (its memory of the others is zeroed when they are next drawn for
                # it: episodes_ended runs for every member) and plays the rows it is drawn for.
                whole = member.actor.act(obs, deterministic=member.deterministic)
                actions = np.asarray(whole)[rows]
            else:
                actions = np.asarray(
                    member.actor.act(obs[rows], deterministic=member.deterministic)
                )
            out = self._put(out, rows, actions, len(obs))
        for indices in ensembles.values():
            first = self.members[indices[0]]
            rows = np.flatnonzero(np.isin(self.assignment, indices))
            which = np.array([self.members[i].ensemble_index for i in self.assignment[rows]])
            assert first.ensemble is not None  # grouped above by their ensemble
            actions = first.ensemble.act_rows(obs[rows], which, first.deterministic)
            out = self._put(out, rows, actions, len(obs))
        assert out is not None
        return out

    @staticmethod
    def _put(out: np.ndarray | None, rows: np.ndarray, actions: np.ndarray, n: int) -> np.ndarray:
        if out is None:
            out = np.zeros((n, *actions.shape[1:]), dtype=actions.dtype)
        out[rows] = actions
        return out

    def episodes_ended(self, done: np.ndarray) -> None:
        """Draw new opponents for the environments whose episode just ended."""
        k = int(done.sum())
        if k and len(self.members) > 1:
            self.assignment[done] = self._draw(k)
        for member in self.members:  # a mixture opponent draws its next member
            episodes_ended(member.actor, done)

    def current(self) -> list[str]:
        """The name of every environment's current opponent."""
        return [self.members[i].name for i in self.assignment]
