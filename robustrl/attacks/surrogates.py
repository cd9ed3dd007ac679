"""The guided attack's surrogates of the victim: its policy F (Eq. 12) and transition H (Eq. 11).

Both are MLPs (:func:`~robustrl.policies.actor_critic.mlp`) behind their own running input
normalizer, which is part of the module: they take raw inputs, and the attack differentiates
through them (H into the adversary's action, F into H's prediction). Regression outputs are
also rescaled by running statistics of their targets (``out = mean + std * net``), so the
networks learn in unit scale while the hinge losses stay in raw units, where eps_a and eps_s
are defined. The statistics are updated from each new rollout *before* it is fitted, and only
from the rows that are fitted (H: valid transitions only).

* :class:`PolicySurrogate` F(o_v) ~ a_v. Box victim: ``forward`` is the action, loss
  mean((|F(o_v) - a_v| - eps_a)_+^2). Discrete victim: ``forward`` is logits, trained with
  cross-entropy (eps_a unused), and :meth:`~PolicySurrogate.predict` gives probabilities, the
  space the attack compares actions in.
* :class:`TransitionSurrogate` H(o_v, a_v, a_a) ~ o_v(t+1), loss
  mean((|H - o_v(t+1)| - eps_s)_+^2) over valid transitions; with ``predict_residual`` the
  network predicts o_v(t+1) - o_v(t) and ``forward`` adds o_v(t) back.
* :class:`SurrogateTrainer` fits both on each rollout with Adam, a replay of the most recent
  rollouts and a seeded held-out share, and reports the fit.

A rollout is a mapping of tensors with leading dims (T, N) or (N,): ``obs_v`` (..., p),
``act_v`` (..., k) for Box or (...) indices for Discrete, ``act_a`` (adversary, likewise),
``next_obs_v`` (..., p) and ``valid`` (...) bool, False where o_v(t+1) is not the successor of
o_v(t) (the last step of an episode).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from robustrl.policies.actor_critic import (
    ACTIVATIONS,
    ActionSpec,
    forward_layers,
    mask_logits,
    mlp,
)
from robustrl.policies.normalizer import RunningNorm
from robustrl.rl.optim import FlatAdam
from robustrl.specs import SurrogateConfig

#: Floor of the output scale, so a target that never varied can still be learned later.
MIN_OUTPUT_STD = 1e-3

ROLLOUT_KEYS = ("obs_v", "act_v", "act_a", "next_obs_v", "valid")


def encode_action(spec: ActionSpec, action: Tensor) -> Tensor:
    """Actions as network inputs (B, size): Box flattened, Discrete indices one-hot.

    Discrete actions are indices (B,) (any dtype), or already a float (B, n) tensor (e.g.
    probabilities, to keep them differentiable), which passes through unchanged.
    """
    if spec.kind == "discrete":
        if action.is_floating_point() and action.dim() >= 2 and action.shape[-1] == spec.n:
            return action
        return F.one_hot(action.long(), spec.n).to(torch.get_default_dtype())
    return action.reshape(*action.shape[: action.dim() - len(spec.shape)], spec.size)


def holdout_split(rows: int, fraction: float, generator: torch.Generator) -> tuple[Tensor, Tensor]:
    """Train and held-out row indices of a fit: a seeded permutation, about ``fraction`` of the
    rows held out (at least one when ``fraction > 0`` and there are two rows, never all)."""
    held = 0 if fraction <= 0 or rows < 2 else min(rows - 1, max(1, round(fraction * rows)))
    perm = torch.randperm(rows, generator=generator)
    return perm[held:], perm[:held]


def _hinge(pred: Tensor, target: Tensor, eps: float) -> Tensor:
    """Per-row mean of ((|pred - target| - eps)_+)^2, the l-inf surrogate of Eq. 11-12."""
    return ((pred - target).abs() - eps).clamp_min(0.0).square().mean(-1)


def _denormalize(norm: RunningNorm, y: Tensor) -> Tensor:
    """``y`` in unit scale mapped back to raw units by ``norm``'s running statistics."""
    mean, std = norm.statistics(y.dtype)
    return mean + std.clamp_min(MIN_OUTPUT_STD) * y


def _check_activation(activation: str) -> None:
    if activation not in ACTIVATIONS:
        raise ValueError(f"unknown activation {activation!r}; choose one of {list(ACTIVATIONS)}")


class PolicySurrogate(nn.Module):
    """F: the victim's policy, learned from its observations and actions (Eq. 12)."""

    fields = ("obs_v", "act_v")

    def __init__(
        self,
        obs_dim: int,
        action: ActionSpec,
        hidden: list[int] | tuple[int, ...] = (64, 64),
        activation: str = "tanh",
        eps_a: float = 0.05,
        action_mask: tuple[int, int] | None = None,
    ) -> None:
        super().__init__()
        _check_activation(activation)
        self.obs_dim, self.action, self.eps_a = obs_dim, action, eps_a
        self.is_discrete = action.kind == "discrete"
        self.normalizer = RunningNorm(obs_dim)
        self.net = mlp([obs_dim, *hidden, action.size], activation, 1.0)
        self.output_norm = None if self.is_discrete else RunningNorm(action.size)
        #: The observation slice of the victim's legal moves (a masked Discrete victim): F's
        #: logits are masked by it, as the victim's own are.
        self.mask_slice = slice(*action_mask) if action_mask is not None else None

    def forward(self, obs: Tensor) -> Tensor:
        """Raw observations (B, p) -> actions (B, k) for Box, logits (B, n) for Discrete
        (masked to the legal moves the observation names, for a masked victim)."""
        out = forward_layers(self.net, self.normalizer.forward(obs))
        if self.mask_slice is not None:
            return mask_logits(out, obs[..., self.mask_slice])
        return out if self.output_norm is None else _denormalize(self.output_norm, out)

    def probs(self, obs: Tensor) -> Tensor:
        """Action probabilities (B, n); Discrete victims only."""
        if not self.is_discrete:
            raise TypeError("probs() is for a Discrete victim; a Box victim's F is its action")
        return self(obs).softmax(-1)

    def predict(self, obs: Tensor) -> Tensor:
        """F in the space the attack compares actions in: actions (Box), probabilities."""
        return self.probs(obs) if self.is_discrete else self(obs)

    def target(self, act_v: Tensor) -> Tensor:
        """The victim's actions as :meth:`predict` outputs them (one-hot for Discrete)."""
        return encode_action(self.action, act_v)

    def row_loss(self, obs: Tensor, act_v: Tensor) -> Tensor:
        """Loss per row (B,): the hinge of Eq. 12 (Box) or cross-entropy (Discrete)."""
        out = self(obs)
        if self.is_discrete:
            return F.cross_entropy(out, act_v.long(), reduction="none")
        return _hinge(out, encode_action(self.action, act_v), self.eps_a)

    def loss(self, obs: Tensor, act_v: Tensor) -> Tensor:
        """Mean training loss of a batch."""
        return self.row_loss(obs, act_v).mean()

    @torch.no_grad()
    def update_normalizers(self, obs: Tensor, act_v: Tensor) -> None:
        """Fold a batch into the input (and, Box, output) statistics."""
        self.normalizer.update(obs)
        if self.output_norm is not None:
            self.output_norm.update(encode_action(self.action, act_v))

    @torch.no_grad()
    def evaluate(self, obs: Tensor, act_v: Tensor) -> dict[str, float]:
        """Fit on a held-out batch: loss, and MAE / max error (Box) or accuracy (Discrete)."""
        out = self(obs)
        if self.is_discrete:
            loss = F.cross_entropy(out, act_v.long())
            accuracy = (out.argmax(-1) == act_v.long()).double().mean()
            return {"loss": float(loss), "accuracy": float(accuracy)}
        target = encode_action(self.action, act_v)
        err = (out - target).abs()
        return {
            "loss": float(_hinge(out, target, self.eps_a).mean()),
            "mae": float(err.mean()),
            "max_err": float(err.max()),
        }


class TransitionSurrogate(nn.Module):
    """H: the victim's next observation given its observation and both actions (Eq. 11)."""

    fields = ("obs_v", "act_v", "act_a", "next_obs_v")

    def __init__(
        self,
        obs_dim: int,
        victim_action: ActionSpec,
        adversary_action: ActionSpec,
        hidden: list[int] | tuple[int, ...] = (40, 16),
        activation: str = "tanh",
        eps_s: float = 0.01,
        predict_residual: bool = True,
    ) -> None:
        super().__init__()
        _check_activation(activation)
        self.obs_dim, self.eps_s, self.predict_residual = obs_dim, eps_s, predict_residual
        self.victim_action, self.adversary_action = victim_action, adversary_action
        self.in_dim = obs_dim + victim_action.size + adversary_action.size
        self.normalizer = RunningNorm(self.in_dim)
        self.net = mlp([self.in_dim, *hidden, obs_dim], activation, 1.0)
        self.output_norm = RunningNorm(obs_dim)

    def inputs(self, obs: Tensor, act_v: Tensor, act_a: Tensor) -> Tensor:
        """The raw network input: concat(o_v, a_v (one-hot if Discrete), a_a)."""
        return torch.cat(
            [
                obs,
                encode_action(self.victim_action, act_v).to(obs.dtype),
                encode_action(self.adversary_action, act_a).to(obs.dtype),
            ],
            dim=-1,
        )

    def _target(self, obs: Tensor, next_obs: Tensor) -> Tensor:
        return next_obs - obs if self.predict_residual else next_obs

    def forward(self, obs: Tensor, act_v: Tensor, act_a: Tensor) -> Tensor:
        """The predicted o_v(t+1) (B, p), differentiable in all three inputs."""
        x = self.normalizer.forward(self.inputs(obs, act_v, act_a))
        out = _denormalize(self.output_norm, forward_layers(self.net, x))
        return obs + out if self.predict_residual else out

    def row_loss(self, obs: Tensor, act_v: Tensor, act_a: Tensor, next_obs: Tensor) -> Tensor:
        """The hinge of Eq. 11 per row (B,)."""
        return _hinge(self(obs, act_v, act_a), next_obs, self.eps_s)

    def loss(
        self,
        obs: Tensor,
        act_v: Tensor,
        act_a: Tensor,
        next_obs: Tensor,
        valid: Tensor | None = None,
    ) -> Tensor:
        """Mean loss over the valid rows (all rows when ``valid`` is None; 0 when none is)."""
        rows = self.row_loss(obs, act_v, act_a, next_obs)
        if valid is None:
            return rows.mean()
        valid = valid.to(torch.bool)
        return torch.where(valid, rows, 0.0).sum() / valid.sum().clamp_min(1)

    @torch.no_grad()
    def update_normalizers(
        self, obs: Tensor, act_v: Tensor, act_a: Tensor, next_obs: Tensor
    ) -> None:
        """Fold a batch of (valid) transitions into the input and target statistics."""
        self.normalizer.update(self.inputs(obs, act_v, act_a))
        self.output_norm.update(self._target(obs, next_obs))

    @torch.no_grad()
    def evaluate(
        self, obs: Tensor, act_v: Tensor, act_a: Tensor, next_obs: Tensor
    ) -> dict[str, float]:
        """Fit on held-out (valid) transitions; ``static_mae`` is the error of o(t+1) = o(t)."""
        pred = self(obs, act_v, act_a)
        err = (pred - next_obs).abs()
        return {
            "loss": float(_hinge(pred, next_obs, self.eps_s).mean()),
            "mae": float(err.mean()),
            "max_err": float(err.max()),
            "static_mae": float((obs - next_obs).abs().mean()),
        }


def flatten_rollout(rollout: Mapping[str, Tensor]) -> dict[str, Tensor]:
    """The rollout's fields with their leading (T, N) dims merged into one row dim.

    The number of leading dims is read off ``obs_v`` (all but its feature dim).
    """
    missing = [k for k in ROLLOUT_KEYS if k not in rollout]
    if missing:
        raise KeyError(f"the rollout lacks the surrogate fields {missing}")
    lead = rollout["obs_v"].shape[:-1]
    rows = int(torch.Size(lead).numel())
    out = {}
    for key in ROLLOUT_KEYS:
        value = rollout[key]
        if tuple(value.shape[: len(lead)]) != tuple(lead):
            raise ValueError(
                f"rollout field {key!r} has shape {tuple(value.shape)}, expected leading dims "
                f"{tuple(lead)}"
            )
        out[key] = value.reshape(rows, *value.shape[len(lead) :]).detach()
    out["valid"] = out["valid"].to(torch.bool)
    if "policy_valid" in rollout:  # turn-based games: the plies where the victim moved
        out["policy_valid"] = rollout["policy_valid"].reshape(rows).to(torch.bool)
    return out


class _Fit:
    """One surrogate's optimizer, replay and per-rollout fitting."""

    def __init__(
        self,
        model: PolicySurrogate | TransitionSurrogate,
        config: SurrogateConfig,
        generator: torch.Generator,
    ) -> None:
        self.model, self.config, self.generator = model, config, generator
        # Adam as torch.optim.Adam computes it, over one flat buffer (robustrl.rl.optim).
        self.optimizer = FlatAdam(model.parameters(), lr=config.learning_rate)
        self.replay: deque[dict[str, Tensor]] = deque(maxlen=config.replay_rollouts)

    def _args(self, data: Mapping[str, Tensor], index: Tensor | None = None) -> list[Tensor]:
        keys = self.model.fields
        return [data[k] if index is None else data[k][index] for k in keys]

    def _split(self, rows: int) -> tuple[Tensor, Tensor]:
        return holdout_split(rows, self.config.holdout_fraction, self.generator)

    def fit(self, data: dict[str, Tensor]) -> dict[str, float]:
        """Update statistics from ``data``, fit data plus replay; metrics, unprefixed."""
        rows = data["obs_v"].shape[0]
        metrics: dict[str, float] = {"rows": float(rows)}
        if rows == 0:
            return metrics
        device = data["obs_v"].device
        train_idx, held_idx = (i.to(device) for i in self._split(rows))
        train = {k: v[train_idx] for k, v in data.items()}
        held = {k: v[held_idx] for k, v in data.items()}
        self.model.update_normalizers(*self._args(train))
        if held_idx.numel() > 0:
            before = self.model.evaluate(*self._args(held))
            metrics["holdout_loss_before"] = before["loss"]
        self.replay.append(train)
        pool = {k: torch.cat([r[k].to(device) for r in self.replay]) for k in train}
        n = pool["obs_v"].shape[0]
        metrics["train_rows"] = float(n)
        size = self.config.batch_size
        for _ in range(self.config.epochs):
            perm = torch.randperm(n, generator=self.generator).to(device)
            total = torch.zeros((), device=device)
            for start in range(0, n, size):
                index = perm[start : start + size]
                loss = self.model.loss(*self._args(pool, index))
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
                total += loss.detach() * index.numel()
        metrics["train_loss"] = float(total) / n
        if held_idx.numel() > 0:
            after = self.model.evaluate(*self._args(held))
            metrics.update({f"holdout_{k}": v for k, v in after.items()})
        return metrics

    def state_dict(self) -> dict[str, Any]:
        return {
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "replay": [dict(r) for r in self.replay],
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.replay.clear()
        self.replay.extend(dict(r) for r in state["replay"])


class SurrogateTrainer:
    """Fits F (unless ``policy`` is None: whitebox) and H on each rollout.

    Per rollout and surrogate: a seeded ``holdout_fraction`` of its rows is held out; the
    normalizers take the remaining rows; the replay keeps the training rows of the last
    ``replay_rollouts`` rollouts; Adam runs ``epochs`` shuffled passes of ``batch_size`` over
    the replay. H sees only valid transitions. :meth:`fit` returns metrics prefixed ``f_``
    and ``h_``: ``rows``, ``train_rows``, ``train_loss`` (mean over the last epoch), and on
    the held-out rows ``holdout_loss_before`` (before this fit), ``holdout_loss``, and
    ``holdout_mae``/``holdout_max_err`` (Box F, H) or ``holdout_accuracy`` (Discrete F), plus
    ``h_holdout_static_mae`` (the error of predicting no change) and ``h_valid_fraction``.
    Holdout metrics are absent when no row is held out.
    """

    def __init__(
        self,
        policy: PolicySurrogate | None,
        transition: TransitionSurrogate,
        config: SurrogateConfig,
        seed: int = 0,
    ) -> None:
        self.policy, self.transition, self.config = policy, transition, config
        self.generator = torch.Generator().manual_seed(seed)
        self._policy_fit = _Fit(policy, config, self.generator) if policy is not None else None
        self._transition_fit = _Fit(transition, config, self.generator)

    @classmethod
    def build(
        cls,
        obs_dim: int,
        victim_action: ActionSpec,
        adversary_action: ActionSpec,
        config: SurrogateConfig,
        *,
        eps_a: float,
        eps_s: float,
        whitebox: bool = False,
        activation: str = "tanh",
        seed: int = 0,
        action_mask: tuple[int, int] | None = None,
    ) -> SurrogateTrainer:
        """F and H as ``config`` sizes them (F omitted when ``whitebox``), with a trainer.

        The weights are initialized from ``seed`` without touching the global random state.
        ``action_mask`` is the slice of the victim's observation that holds its legal moves.
        """
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            policy = None
            if not whitebox:
                policy = PolicySurrogate(
                    obs_dim, victim_action, config.policy_hidden, activation, eps_a, action_mask
                )
            transition = TransitionSurrogate(
                obs_dim,
                victim_action,
                adversary_action,
                config.transition_hidden,
                activation,
                eps_s,
                config.predict_residual,
            )
        return cls(policy, transition, config, seed)

    def fit(self, rollout: Mapping[str, Tensor]) -> dict[str, float]:
        """Fit the surrogates on one rollout (see the class doc); returns their metrics."""
        data = flatten_rollout(rollout)
        metrics: dict[str, float] = {}
        if self._policy_fit is not None:
            # In a turn-based game F learns from the plies where the victim moved only.
            rows = data.get("policy_valid")
            fields = {k: data[k] if rows is None else data[k][rows] for k in PolicySurrogate.fields}
            metrics.update({f"f_{k}": v for k, v in self._policy_fit.fit(fields).items()})
        valid = data["valid"]
        fields = {k: data[k][valid] for k in TransitionSurrogate.fields}
        metrics.update({f"h_{k}": v for k, v in self._transition_fit.fit(fields).items()})
        metrics["h_valid_fraction"] = float(valid.double().mean()) if valid.numel() else 0.0
        return metrics

    def state_dict(self) -> dict[str, Any]:
        """Weights, normalizers, optimizers, replays and random state (tensors, dicts, lists)."""
        state: dict[str, Any] = {
            "generator": self.generator.get_state(),
            "transition": self._transition_fit.state_dict(),
        }
        if self._policy_fit is not None:
            state["policy"] = self._policy_fit.state_dict()
        return state

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned."""
        self.generator.set_state(state["generator"])
        self._transition_fit.load_state_dict(state["transition"])
        if self._policy_fit is not None:
            self._policy_fit.load_state_dict(state["policy"])
