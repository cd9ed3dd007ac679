"""Vectorized PPO (Schulman et al. 2017) for one seat of a batched two-player game.

One iteration: a rollout of ``num_steps`` steps in ``num_envs`` environments against an
:class:`~robustrl.rl.opponents.OpponentPool`, GAE(lambda) with bootstrapping on truncation
(:func:`~robustrl.rl.gae.compute_gae`), then ``update_epochs`` passes of ``num_minibatches``
minibatches of the clipped surrogate, the clipped value loss and the entropy bonus, with
advantage normalization, global gradient clipping and a linearly annealed learning rate.

Everything else plugs in through :class:`Extension`: extra per-step rollout data, extra loss
terms (the guided attack adds ``c_ad * lambda * L_ad``), per-iteration logging and evaluation.

Checkpoints: every ``checkpoint_every`` iterations the trainer saves the policy, the optimizer,
the counters and every extension's state, and then restarts the game, the opponent draws and
torch's RNG from seeds derived from ``(seed, iteration)``. A resumed run does exactly the same at
the same iteration, so a run killed at any moment and resumed from its last checkpoint produces
the same results as an uninterrupted one, without serializing any game state.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from robustrl.errors import ArtifactError
from robustrl.games.base import WIN_0, WIN_1, Game, StepResult
from robustrl.policies.actor_critic import ActorCritic
from robustrl.rl import checkpoint
from robustrl.rl.gae import compute_gae
from robustrl.rl.losses import clipped_surrogate, normalize, value_loss
from robustrl.rl.opponents import OpponentPool
from robustrl.specs import PPOConfig
from robustrl.storage import append_line, ensure_dir, read_json_lines, write_text

CHECKPOINT = "checkpoint.pt"
METRICS = "metrics.jsonl"


class Extension:
    """A plug-in of the trainer; every method is optional and does nothing by default."""

    name = "extension"

    def on_rollout_start(self, trainer: PPOTrainer) -> None:
        """Called before each rollout."""

    def on_step(
        self,
        trainer: PPOTrainer,
        t: int,
        opp_obs: np.ndarray,
        opp_actions: np.ndarray,
        result: StepResult,
    ) -> None:
        """Called after each step with the opponent's observations and actions of that step."""

    def on_rollout_end(self, trainer: PPOTrainer) -> dict[str, float]:
        """Called after the rollout and GAE, before the update; returns metrics to log."""
        return {}

    def loss(
        self, trainer: PPOTrainer, batch: dict[str, torch.Tensor]
    ) -> tuple[torch.Tensor, dict[str, float]] | None:
        """An extra term to minimize on a minibatch (flattened rollout fields), or None."""
        return None

    def on_iteration(self, trainer: PPOTrainer, metrics: dict[str, Any]) -> None:
        """Called after each update with the iteration's metrics (may add to them)."""

    def state_dict(self) -> dict[str, Any]:
        """State to checkpoint (tensors, numbers, lists and dicts only)."""
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned."""


class RolloutBuffer:
    """Rollout fields of shape (T, N, ...) by name; extensions may add their own fields."""

    def __init__(self, steps: int, num_envs: int) -> None:
        self.steps, self.num_envs = steps, num_envs
        self.fields: dict[str, torch.Tensor] = {}

    def allocate(
        self, name: str, shape: Sequence[int] = (), dtype: torch.dtype = torch.float32
    ) -> None:
        """Create (or keep) a field of per-step shape ``shape``."""
        full = (self.steps, self.num_envs, *shape)
        existing = self.fields.get(name)
        if existing is None or existing.shape != full or existing.dtype != dtype:
            self.fields[name] = torch.zeros(full, dtype=dtype)

    def store(self, name: str, t: int, value: np.ndarray | torch.Tensor) -> None:
        """Write step ``t`` of a field."""
        self.fields[name][t] = torch.as_tensor(value)

    def flat(self, name: str) -> torch.Tensor:
        """A field with its (T, N) dimensions merged."""
        tensor = self.fields[name]
        return tensor.reshape(self.steps * self.num_envs, *tensor.shape[2:])


@dataclass
class EpisodeStats:
    """Counts of finished episodes from the learner's point of view, reset every iteration."""

    wins: int = 0
    ties: int = 0
    losses: int = 0
    returns: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)

    @property
    def episodes(self) -> int:
        """Finished episodes."""
        return self.wins + self.ties + self.losses


@dataclass
class TrainResult:
    """Summary of a finished training run."""

    timesteps: int
    iterations: int
    wall_s: float
    steps_per_s: float
    resumed_from: int | None
    last_metrics: dict[str, Any]


def _derive_seed(seed: int, iteration: int, stream: int) -> int:
    return int(np.random.SeedSequence([seed, iteration, stream]).generate_state(1)[0])


class PPOTrainer:
    """Trains ``policy`` at ``seat`` of ``game`` against ``opponents`` for ``total_timesteps``.

    ``run_dir`` (optional) receives ``metrics.jsonl`` and ``checkpoint.pt``; with ``resume`` a
    run continues from the checkpoint found there.
    """

    def __init__(
        self,
        game: Game,
        seat: int,
        policy: ActorCritic,
        opponents: OpponentPool,
        config: PPOConfig,
        total_timesteps: int,
        seed: int = 0,
        run_dir: str | Path | None = None,
        extensions: Sequence[Extension] = (),
        checkpoint_every: int = 10,
        resume: bool = False,
        frozen_actor: bool = False,
    ) -> None:
        if game.num_envs != config.num_envs:
            raise ValueError(
                f"the game has {game.num_envs} envs but the config says {config.num_envs}"
            )
        if policy.critic is None:
            raise ValueError("PPO needs a critic; use policy.with_fresh_critic() first")
        torch.set_num_threads(1)
        self.game, self.seat, self.policy, self.opponents = game, seat, policy, opponents
        self.config = config
        self.seed = seed
        self.extensions = list(extensions)
        self.batch_size = config.num_envs * config.num_steps
        self.num_iterations = max(1, math.ceil(total_timesteps / self.batch_size))
        self.total_timesteps = self.num_iterations * self.batch_size
        self.checkpoint_every = max(1, checkpoint_every)
        self.run_dir = Path(run_dir) if run_dir is not None else None
        self.resume = resume
        self.frozen_actor = frozen_actor
        params = [
            p
            for n, p in policy.named_parameters()
            if not (frozen_actor and not n.startswith("critic."))
        ]
        self.optimizer = torch.optim.Adam(params, lr=config.learning_rate, eps=1e-5, foreach=True)
        self.buffer = RolloutBuffer(config.num_steps, config.num_envs)
        obs_dim = int(np.prod(game.observation_spaces[seat].shape))
        action_shape = () if policy.is_discrete else (policy.arch.action.size,)
        self.buffer.allocate("obs", (obs_dim,))
        self.buffer.allocate(
            "actions", action_shape, torch.int64 if policy.is_discrete else torch.float32
        )
        for name in ("logprobs", "values", "rewards", "final_values", "advantages", "returns"):
            self.buffer.allocate(name)
        for name in ("terminated", "truncated"):
            self.buffer.allocate(name, dtype=torch.bool)
        self.iteration = 0
        self.global_step = 0
        self.stats = EpisodeStats()
        self._episode_return = np.zeros(config.num_envs)
        self._episode_length = np.zeros(config.num_envs, dtype=np.int64)
        self.obs: np.ndarray
        self.opp_obs: np.ndarray
        self._resumed_metrics: dict[str, Any] = {}

    # -- seeding and checkpoints -----------------------------------------------------------

    def _restart_streams(self) -> None:
        """Reset the game and reseed every random stream from (seed, iteration)."""
        it = self.iteration
        obs = self.game.reset(_derive_seed(self.seed, it, 0))
        self.obs, self.opp_obs = obs[self.seat], obs[1 - self.seat]
        self.opponents.reseed(_derive_seed(self.seed, it, 1))
        torch.manual_seed(_derive_seed(self.seed, it, 2))
        self._episode_return[:] = 0
        self._episode_length[:] = 0

    def checkpoint_path(self) -> Path | None:
        """Where this run's checkpoint lives (None without a run directory)."""
        return self.run_dir / CHECKPOINT if self.run_dir else None

    def save_checkpoint(self, last_metrics: dict[str, Any] | None = None) -> None:
        """Write the checkpoint atomically, with its digest (:mod:`robustrl.rl.checkpoint`)."""
        path = self.checkpoint_path()
        if path is None:
            return
        state = {
            "identity": self._identity(),
            "iteration": self.iteration,
            "global_step": self.global_step,
            "policy": self.policy.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "extensions": {ext.name: ext.state_dict() for ext in self.extensions},
            # A run resumed at its end reports the same last metrics as an uninterrupted one.
            "last_metrics": json.dumps(last_metrics or {}),
        }
        checkpoint.save(path, state)

    def _identity(self) -> dict[str, Any]:
        """What a checkpoint must match to be resumed by this trainer."""
        return {
            "seed": self.seed,
            "seat": self.seat,
            "num_iterations": self.num_iterations,
            "batch_size": self.batch_size,
            "config": self.config.digest(),
        }

    def _check_state(self, state: dict[str, Any]) -> None:
        if state.get("identity") != self._identity():
            raise ValueError("it belongs to a run with other settings")
        if not 0 <= int(state.get("iteration", -1)) <= self.num_iterations:
            raise ValueError("its iteration counter is out of range")
        checkpoint.finite_tensors(state.get("policy"), "policy")

    def _load_checkpoint(self) -> int | None:
        path = self.checkpoint_path()
        if not (self.resume and path is not None):
            return None
        state = checkpoint.load(path, self._check_state)
        if state is None:
            return None
        try:
            self.policy.load_state_dict(state["policy"])
            self.optimizer.load_state_dict(state["optimizer"])
            for ext in self.extensions:
                ext.load_state_dict(state["extensions"].get(ext.name, {}))
        except (KeyError, RuntimeError, ValueError) as exc:
            raise ArtifactError(
                f"{path}: verified but does not fit this trainer ({exc}); delete it to start "
                "this job from the beginning"
            ) from exc
        self.iteration = int(state["iteration"])
        self.global_step = int(state["global_step"])
        self._resumed_metrics = json.loads(state.get("last_metrics") or "{}")
        self._truncate_metrics(self.iteration)
        return self.iteration

    def _truncate_metrics(self, iteration: int) -> None:
        """Drop metric lines written after the checkpoint, so a resumed log has no duplicates."""
        path = self.run_dir / METRICS if self.run_dir else None
        if path is None or not path.is_file():
            return
        kept = [r for r in read_json_lines(path) if r.get("iteration", iteration + 1) <= iteration]
        write_text(path, "".join(json.dumps(r) + "\n" for r in kept))

    # -- rollout ---------------------------------------------------------------------------

    def collect(self) -> None:
        """Play one rollout and fill the buffer (rewards already include truncation bootstraps)."""
        # Outside inference mode: fields an extension allocates here take part in its loss.
        for ext in self.extensions:
            ext.on_rollout_start(self)
        with torch.inference_mode():
            self._rollout()

    def _rollout(self) -> None:
        buf, policy, seat = self.buffer, self.policy, self.seat
        for t in range(self.config.num_steps):
            obs = torch.as_tensor(self.obs)
            action, logprob = policy.sample(obs)
            value = policy.value(obs)
            opp_actions = self.opponents.act(self.opp_obs)
            act = action.numpy()
            pair = (act, opp_actions) if seat == 0 else (opp_actions, act)
            result = self.game.step(*pair)
            final_values = torch.zeros(self.config.num_envs)
            if result.truncated.any():
                rows = np.flatnonzero(result.truncated)
                final_values[rows] = policy.value(torch.as_tensor(result.final_obs[seat][rows]))
            buf.store("obs", t, obs)
            buf.store("actions", t, action)
            buf.store("logprobs", t, logprob)
            buf.store("values", t, value)
            buf.store("rewards", t, result.reward[seat])
            buf.store("terminated", t, result.terminated)
            buf.store("truncated", t, result.truncated)
            buf.store("final_values", t, final_values)
            for ext in self.extensions:
                ext.on_step(self, t, self.opp_obs, opp_actions, result)
            self._count_episodes(result)
            self.opponents.episodes_ended(result.done)
            self.obs, self.opp_obs = result.obs[seat], result.obs[1 - seat]
            self.global_step += self.config.num_envs
        last_values = policy.value(torch.as_tensor(self.obs))
        f = buf.fields
        advantages, returns = compute_gae(
            f["rewards"],
            f["values"],
            f["terminated"],
            f["truncated"],
            f["final_values"],
            last_values,
            self.config.gamma,
            self.config.gae_lambda,
        )
        f["advantages"].copy_(advantages)
        f["returns"].copy_(returns)

    def _count_episodes(self, result: StepResult) -> None:
        self._episode_return += result.reward[self.seat]
        self._episode_length += 1
        done = result.done
        if not done.any():
            return
        win = WIN_0 if self.seat == 0 else WIN_1
        lose = WIN_1 if self.seat == 0 else WIN_0
        outcomes = result.outcome[done]
        self.stats.wins += int((outcomes == win).sum())
        self.stats.losses += int((outcomes == lose).sum())
        self.stats.ties += int(len(outcomes) - (outcomes == win).sum() - (outcomes == lose).sum())
        self.stats.returns += self._episode_return[done].tolist()
        self.stats.lengths += self._episode_length[done].tolist()
        self._episode_return[done] = 0
        self._episode_length[done] = 0

    # -- update ----------------------------------------------------------------------------

    def update(self) -> dict[str, float]:
        """The PPO update on the current buffer; returns its diagnostics."""
        cfg, policy = self.config, self.policy
        frac = 1.0 - self.iteration / self.num_iterations
        lr = cfg.learning_rate * frac if cfg.anneal_lr else cfg.learning_rate
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        names = list(self.buffer.fields)
        flat = {name: self.buffer.flat(name) for name in names}
        minibatch = max(1, self.batch_size // cfg.num_minibatches)
        logs: dict[str, list[float]] = {}
        clipfracs, approx_kl = [], 0.0
        stop = False
        for _epoch in range(cfg.update_epochs):
            order = torch.randperm(self.batch_size)
            for start in range(0, self.batch_size, minibatch):
                idx = order[start : start + minibatch]
                batch = {name: tensor[idx] for name, tensor in flat.items()}
                newlogp, entropy, newvalue, head = policy.evaluate_with_head(
                    batch["obs"], batch["actions"]
                )
                batch["head"] = head  # the actor's output, for extensions' loss terms
                logratio = newlogp - batch["logprobs"]
                ratio = logratio.exp()
                with torch.no_grad():
                    approx_kl = float(((ratio - 1) - logratio).mean())  # Schulman's k3 estimator
                    clipfracs.append(float(((ratio - 1.0).abs() > cfg.clip_coef).float().mean()))
                adv = normalize(batch["advantages"]) if cfg.norm_adv else batch["advantages"]
                pg_loss = clipped_surrogate(adv, ratio, cfg.clip_coef)
                v_loss = value_loss(
                    newvalue,
                    batch["values"],
                    batch["returns"],
                    cfg.clip_coef if cfg.clip_vloss else None,
                )
                entropy_loss = entropy.mean()
                if self.frozen_actor:
                    loss = v_loss * cfg.vf_coef
                else:
                    loss = pg_loss - cfg.ent_coef * entropy_loss + cfg.vf_coef * v_loss
                for ext in self.extensions:
                    extra = ext.loss(self, batch)
                    if extra is not None:
                        term, term_logs = extra
                        loss = loss + term
                        for key, value in term_logs.items():
                            logs.setdefault(f"{ext.name}/{key}", []).append(value)
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.max_grad_norm)
                self.optimizer.step()
                for key, value in (
                    ("pg_loss", pg_loss),
                    ("v_loss", v_loss),
                    ("entropy", entropy_loss),
                ):
                    logs.setdefault(key, []).append(float(value.detach()))
                if cfg.target_kl is not None and approx_kl > cfg.target_kl:
                    stop = True
                    break
            if stop:
                break
        values, returns = flat["values"], flat["returns"]
        var = float(returns.var())
        explained = float("nan") if var == 0 else 1.0 - float((returns - values).var()) / var
        out = {key: float(np.mean(v)) for key, v in logs.items()}
        out.update(
            learning_rate=lr,
            approx_kl=approx_kl,
            clipfrac=float(np.mean(clipfracs)) if clipfracs else 0.0,
            explained_variance=explained,
        )
        # A frozen actor keeps its normalizer too: new statistics would change its actions.
        if policy.arch.normalize_obs and not self.frozen_actor:
            policy.normalizer.update(flat["obs"])
        return out

    # -- the loop --------------------------------------------------------------------------

    def train(self, progress: Any = None) -> TrainResult:
        """Run (or resume) training to ``total_timesteps``; returns a summary."""
        if self.run_dir is not None:
            ensure_dir(self.run_dir)
        resumed = self._load_checkpoint()
        if resumed is None and self.run_dir is not None:
            write_text(self.run_dir / METRICS, "")
        start_step, start = self.global_step, time.perf_counter()
        metrics: dict[str, Any] = dict(self._resumed_metrics)
        while self.iteration < self.num_iterations:
            if self.iteration % self.checkpoint_every == 0 or self.iteration == resumed:
                self._restart_streams()
            tick = time.perf_counter()
            self.stats = EpisodeStats()
            self.policy.eval()
            self.collect()
            rollout_s = time.perf_counter() - tick
            ext_logs: dict[str, float] = {}
            for ext in self.extensions:
                ext_logs.update(ext.on_rollout_end(self))
            self.policy.train()
            update_logs = self.update()
            self.iteration += 1
            elapsed = time.perf_counter() - tick
            stats = self.stats
            metrics = {
                "iteration": self.iteration,
                "timesteps": self.global_step,
                "episodes": stats.episodes,
                "win_rate": stats.wins / stats.episodes if stats.episodes else None,
                "tie_rate": stats.ties / stats.episodes if stats.episodes else None,
                "mean_return": float(np.mean(stats.returns)) if stats.returns else None,
                "mean_length": float(np.mean(stats.lengths)) if stats.lengths else None,
                "sps": round(self.batch_size / elapsed),
                "rollout_sps": round(self.batch_size / rollout_s),
                **update_logs,
                **ext_logs,
            }
            for ext in self.extensions:
                ext.on_iteration(self, metrics)
            if self.run_dir is not None:
                append_line(self.run_dir / METRICS, json.dumps(metrics))
            if self.iteration % self.checkpoint_every == 0 or self.iteration == self.num_iterations:
                self.save_checkpoint(metrics)
            if progress is not None:
                progress(metrics, self)
        wall = time.perf_counter() - start
        done_steps = self.global_step - start_step
        return TrainResult(
            self.global_step,
            self.iteration,
            wall,
            done_steps / wall if wall > 0 else 0.0,
            resumed,
            metrics,
        )
