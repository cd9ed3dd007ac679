"""Vectorized PPO (Schulman et al. 2017) for one seat of a batched two-player game.

One iteration: a rollout of ``num_steps`` steps in ``num_envs`` environments against an
:class:`~robustrl.rl.opponents.OpponentPool`, GAE(lambda) with bootstrapping on truncation
(:func:`~robustrl.rl.gae.compute_gae`), then ``update_epochs`` passes of ``num_minibatches``
minibatches of the clipped surrogate, the value loss and the entropy bonus
(:meth:`PPOTrainer.minibatch_loss`), with global gradient clipping. Value clipping, advantage
normalization, the linearly annealed learning rate and the ``target_kl`` early stop are
switched by :class:`~robustrl.specs.PPOConfig`.

Turn-based games (``game.turn_based``, the PettingZoo board games): the rollout still steps
every ply, and records in ``acting`` the plies where the learner moved (``game.to_act()``);
advantages run over the learner's own moves (:func:`~robustrl.rl.gae.compute_turn_gae`: the
reward of a move is what the learner receives until its next move) and the update trains on
those rows alone. Timesteps still count plies x environments.

Recurrent (LSTM) learners (:class:`~robustrl.policies.recurrent.LSTMActorCritic`): the
rollout carries each environment's memory and the update's minibatches are whole environments,
unrolled again from the rollout's first memory (:mod:`robustrl.rl.recurrent`); with
``num_minibatches`` parts of the ``num_envs`` environments.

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
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from robustrl.errors import ArtifactError
from robustrl.games.base import WIN_0, WIN_1, Game, StepResult
from robustrl.migrations import CHECKPOINT_FORMAT, upgrade
from robustrl.policies.actor_critic import ActorCritic
from robustrl.policies.normalizer import RunningNorm
from robustrl.policies.recurrent import LSTMActorCritic
from robustrl.rl import checkpoint
from robustrl.rl.gae import compute_gae, compute_turn_gae
from robustrl.rl.losses import clipped_surrogate, normalize, value_loss
from robustrl.rl.opponents import OpponentPool
from robustrl.rl.optim import FlatAdam
from robustrl.rl.recurrent import (
    EPISODE_ENDS,
    MEMORY,
    Memory,
    RolloutMemory,
    evaluate_sequences,
)
from robustrl.rl.tensorboard import EventLog
from robustrl.specs import PPOConfig
from robustrl.storage import (
    append_line,
    ensure_dir,
    read_json_lines,
    try_parse_json,
    write_text,
)

CHECKPOINT = "checkpoint.pt"
#: Buffer fields only the rollout's GAE reads; the update's minibatches leave them out.
ROLLOUT_ONLY = frozenset({"rewards", "final_values", "terminated", "truncated"})
METRICS = "metrics.jsonl"


#: Longest JSON record (metrics, time spent) a checkpoint carries.
MAX_STATE_JSON_BYTES = 1 << 20


def _json_record(state: dict[str, Any], key: str) -> dict[str, Any] | None:
    """A checkpoint's JSON text under ``key`` as an object (None when absent or null), parsed
    within the JSON bounds; ValueError when it is anything else."""
    raw = state.get(key)
    if not raw or raw in ("null", b"null"):
        return None
    value = try_parse_json(raw, MAX_STATE_JSON_BYTES) if isinstance(raw, str | bytes) else None
    if not isinstance(value, dict):
        raise ValueError(f"its {key!r} record is not a bounded JSON object")
    return value


def _check_records(state: dict[str, Any]) -> None:
    """ValueError unless a checkpoint's JSON records are those robustrl writes (a checkpoint
    verifies by its own digest, so a crafted one verifies too)."""
    _json_record(state, "last_metrics")
    elapsed = _json_record(state, "elapsed")
    if elapsed is not None and not (
        isinstance(elapsed.get("wall_s"), int | float)
        and not isinstance(elapsed.get("wall_s"), bool)
        and isinstance(elapsed.get("seconds"), dict)
    ):
        raise ValueError("its 'elapsed' record is not the one robustrl writes")


class Extension:
    """A plug-in of the trainer; every method is optional and does nothing by default.

    Every hook receives the running :class:`PPOTrainer` as ``trainer`` (its ``buffer``,
    ``policy``, ``iteration``, ``global_step``, ...). ``name`` prefixes the extension's loss logs
    (``<name>/<key>``) and keys its state in the checkpoint, so it must be unique in a trainer.
    """

    name = "extension"
    measure_gradients = False
    """Log, once per update, the actor-gradient norm of this extension's term against PPO's.

    On the update's first minibatch the trainer differentiates PPO's actor objective and the
    term separately (``torch.autograd.grad``, which leaves ``.grad`` and so the training
    untouched) and logs ``grad_norm_ppo``, ``<name>/grad_norm``, ``<name>/grad_ratio`` (term /
    PPO) and ``<name>/grad_cosine``, all before the global-norm clip.
    """

    def on_game_reset(self, trainer: PPOTrainer) -> None:
        """Called where the trainer resets the game (where a run starts or resumes, and at every
        checkpoint boundary): what follows the episodes in progress starts afresh here.

        :param trainer: the trainer, its game just reset (``trainer.opp_obs`` is the opponent's
            first observation).
        """

    def on_rollout_start(self, trainer: PPOTrainer) -> None:
        """Called before each rollout, outside inference mode: allocate buffer fields here.

        :param trainer: the trainer; ``trainer.buffer.allocate`` adds a field of its own.
        """

    def on_step(
        self,
        trainer: PPOTrainer,
        t: int,
        opp_obs: np.ndarray,
        opp_actions: np.ndarray,
        result: StepResult,
    ) -> None:
        """Called after each step of the rollout (in inference mode).

        :param trainer: the trainer; ``trainer.buffer.store(name, t, ...)`` fills a field.
        :param t: the step's index in the rollout, ``0 <= t < num_steps``.
        :param opp_obs: the opponent seat's observations (N, ...) that it acted on at step ``t``.
        :param opp_actions: the opponent's actions (N, ...) of step ``t``.
        :param result: the game's result of step ``t`` (rewards, episode ends, next observations).
        """

    def shape_rewards(self, trainer: PPOTrainer) -> None:
        """Called after the rollout, before GAE (outside inference mode): add to the rewards.

        :param trainer: the trainer; ``trainer.buffer.fields["rewards"]`` (T, N) holds the
            game's rewards of the learner and may be changed in place (an intrinsic bonus).
            The episode statistics keep counting the game's own rewards.
        """

    def on_rollout_end(self, trainer: PPOTrainer) -> dict[str, float]:
        """Called after the rollout and GAE, before the update; returns metrics to log.

        :param trainer: the trainer; its buffer holds the whole rollout, ``advantages`` and
            ``returns`` included.
        :return: metrics merged into the iteration's metrics (after the update's diagnostics).
        """
        return {}

    def loss(
        self, trainer: PPOTrainer, batch: dict[str, torch.Tensor]
    ) -> tuple[torch.Tensor, dict[str, float]] | None:
        """An extra term to minimize on a minibatch, or None; called once per minibatch.

        :param trainer: the trainer.
        :param batch: every buffer field but the rollout-only ones (:data:`ROLLOUT_ONLY`),
            flattened over (T, N) and indexed by the minibatch, plus ``batch["head"]``, the
            actor's raw output (mean action or logits) of the PPO loss' own forward pass,
            through which a term can reach the actor's parameters.
        :return: ``(term, logs)``: a scalar tensor added to the PPO loss, and floats logged
            as ``<name>/<key>`` (averaged over the update's minibatches); or None.
        """
        return None

    def on_iteration(self, trainer: PPOTrainer, metrics: dict[str, Any]) -> None:
        """Called after each update, before the metrics are logged and checkpointed.

        :param trainer: the trainer; ``trainer.iteration`` already counts this iteration.
        :param metrics: the iteration's metrics; keys added here are logged with them.
        """

    def state_dict(self) -> dict[str, Any]:
        """State to checkpoint (tensors, numbers, strings, lists and dicts only).

        :return: what :meth:`load_state_dict` receives on resume; the checkpoint is read back
            with ``torch.load(weights_only=True)``, which refuses any other object.
        """
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned.

        :param state: the saved state; ``{}`` when the checkpoint has none for this ``name``.
        """


class RolloutBuffer:
    """Rollout fields of shape (T, N, ...) by name; extensions may add their own fields.

    The trainer's own fields: ``obs``, ``actions``, ``logprobs`` and ``values`` (of the policy
    that played), ``rewards``, ``terminated``, ``truncated``, ``final_values`` (V of the true
    last observation of an episode truncated at that step, else 0), and ``advantages`` and
    ``returns`` (GAE(lambda), Schulman et al. 2016, filled after the rollout).

    :param steps: T, the steps per environment of a rollout (``num_steps``).
    :param num_envs: N, the environments stepped together.
    """

    def __init__(self, steps: int, num_envs: int) -> None:
        self.steps, self.num_envs = steps, num_envs
        self.fields: dict[str, torch.Tensor] = {}

    def allocate(
        self, name: str, shape: Sequence[int] = (), dtype: torch.dtype = torch.float32
    ) -> None:
        """Create a zero field of per-step shape ``shape``, or keep (uncleared) one that fits.

        :param name: the field's name (a key of :attr:`fields` and of the update's minibatches).
        :param shape: the shape of one step of one environment; ``()`` for a scalar per step.
        :param dtype: the field's dtype.
        """
        full = (self.steps, self.num_envs, *shape)
        existing = self.fields.get(name)
        if existing is None or existing.shape != full or existing.dtype != dtype:
            self.fields[name] = torch.zeros(full, dtype=dtype)

    def store(self, name: str, t: int, value: np.ndarray | torch.Tensor) -> None:
        """Write step ``t`` of a field.

        :param name: an allocated field.
        :param t: the step, ``0 <= t < steps``.
        :param value: the values of the N environments at that step, shape (N, ...).
        """
        self.fields[name][t] = torch.as_tensor(value)

    def flat(self, name: str) -> torch.Tensor:
        """A field with its (T, N) dimensions merged into T * N rows (a view, step-major).

        :param name: an allocated field.
        """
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
    #: Wall seconds of the whole run: this call's, plus, after a resume, those recorded in the
    #: checkpoint up to where it was taken (work redone after a kill counts once).
    wall_s: float
    #: Throughput of this call: its timesteps over its seconds.
    steps_per_s: float
    resumed_from: int | None
    last_metrics: dict[str, Any]
    #: Seconds per phase, over the whole run as ``wall_s``: ``rollout``, ``update`` and each
    #: extension's hooks (``evaluation``: the learning curve; ``guided``: surrogates, explainer).
    seconds: dict[str, float] = field(default_factory=dict)
    #: Timesteps trained by this call (fewer than ``timesteps`` after a resume).
    trained_steps: int = 0
    #: False when the run resumed from a checkpoint whose time before it is unknown (``elapsed``
    #: null): ``wall_s`` and ``seconds`` then cover only what ran since.
    wall_complete: bool = True


@dataclass
class MinibatchLoss:
    """The loss of one minibatch and what the update logs of it."""

    loss: torch.Tensor
    """The scalar to minimize: PPO's loss plus every extension's term."""
    approx_kl: float
    """Schulman's k3 estimate of KL(pi_old || pi_new), ``E[(r - 1) - log r]``."""
    clipfrac: float
    """Share of samples whose ratio lies outside ``[1 - clip_coef, 1 + clip_coef]``."""
    logs: dict[str, float]
    """``<extension>/<key>`` logs, then ``pg_loss``, ``v_loss`` and ``entropy``."""
    terms: dict[str, torch.Tensor] = field(default_factory=dict)
    """The actor objective of PPO (``"ppo"``) and each extension's term, by name, for the
    gradient diagnostics."""


def explained_variance(predicted: torch.Tensor, target: torch.Tensor) -> float:
    """``1 - Var[target - predicted] / Var[target]`` (NaN when Var[target] is 0 or no rows)."""
    if target.numel() < 2:
        return float("nan")
    var = float(target.var())
    return float("nan") if var == 0 else 1.0 - float((target - predicted).var()) / var


def _derive_seed(seed: int, iteration: int, stream: int) -> int:
    return int(np.random.SeedSequence([seed, iteration, stream]).generate_state(1)[0])


class PPOTrainer:
    """Trains ``policy`` at ``seat`` of ``game`` against ``opponents`` for ``total_timesteps``.

    Proximal Policy Optimization with the clipped surrogate objective (Schulman et al. 2017,
    "Proximal Policy Optimization Algorithms", arXiv:1707.06347), in the form of CleanRL's
    ``ppo_continuous_action.py`` (Huang et al. 2022, "The 37 Implementation Details of Proximal
    Policy Optimization"), with GAE(lambda) advantages (Schulman et al. 2016, "High-Dimensional
    Continuous Control Using Generalized Advantage Estimation") bootstrapped at time limits
    (Pardo et al. 2018, "Time Limits in Reinforcement Learning"). Results are bitwise
    reproducible with one torch thread, which robustrl's entry points set
    (``robustrl.audit.executors.one_torch_thread``).

    :param game: the batched two-player game; its ``num_envs`` must equal ``config.num_envs``.
    :param seat: the seat the learner plays (0 or 1); the opponents play the other one.
    :param policy: the actor-critic to train, in place, feed-forward or recurrent (an
        :class:`~robustrl.policies.recurrent.LSTMActorCritic`, in a simultaneous-move game
        with ``num_envs >= num_minibatches``); it must have a critic
        (``policy.with_fresh_critic()`` adds one).
    :param opponents: the pool the other seat's player is drawn from, per episode.
    :param config: the PPO hyperparameters, each field documented in
        :class:`~robustrl.specs.PPOConfig`; ``num_envs`` is N and ``num_steps`` is T of
        Algorithm 1 of Schulman et al. 2017, ``update_epochs`` its K, and its minibatch size M
        is ``N * T // num_minibatches``. ``clip_coef`` is the epsilon of the clipped surrogate
        L^CLIP (Eq. 7) and, with ``clip_vloss``, the range the value loss clips the new values
        to around the old ones (OpenAI Baselines' ``ppo2``; Engstrom et al. 2020,
        "Implementation Matters in Deep Policy Gradients"). ``vf_coef`` and ``ent_coef`` are
        c1 and c2 of the combined objective (Eq. 9). ``gamma`` and ``gae_lambda`` are the
        discount and the lambda of GAE(lambda) (Schulman et al. 2016). ``learning_rate`` is
        Adam's step size (Kingma and Ba 2015); with ``anneal_lr`` iteration i (from 0) uses
        ``learning_rate * (1 - i / num_iterations)``. ``max_grad_norm`` clips the global
        gradient norm (Pascanu et al. 2013); ``norm_adv`` normalizes the advantages per
        minibatch; ``target_kl`` ends an update at the first minibatch whose approximate KL
        exceeds it.
    :param total_timesteps: samples (steps x environments) to train for, rounded up to whole
        iterations of ``num_envs * num_steps`` (``self.total_timesteps`` is the rounded value).
    :param seed: the root of every random stream: at each checkpoint boundary the game is
        reset, the opponent draws are reseeded and ``torch.manual_seed`` is called with seeds
        derived from ``(seed, iteration)``. The policy's initial weights are not drawn here.
    :param run_dir: where ``metrics.jsonl`` (one JSON line per iteration) and ``checkpoint.pt``
        are written; None writes nothing.
    :param extensions: plug-ins that add rollout fields, loss terms, metrics or evaluations
        (:class:`Extension`), called in this order.
    :param checkpoint_every: iterations between checkpoints (and stream restarts); the last
        iteration is always checkpointed. Values below 1 count as 1.
    :param resume: continue from the checkpoint in ``run_dir`` when one verifies and belongs to
        this run (same seed, seat, iteration count, batch size and config); otherwise start
        from the beginning.
    :param frozen_actor: train only the critic (a value warm-up): the optimizer gets only the
        ``critic.`` parameters, the loss is the value term (plus any extension term), and the
        observation normalizer is not updated.
    """

    def __init__(
        self,
        game: Game,
        seat: int,
        policy: ActorCritic | LSTMActorCritic,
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
        self.game, self.seat, self.policy, self.opponents = game, seat, policy, opponents
        #: A recurrent learner's memory through the rollouts (None: a feed-forward learner).
        self.memory: RolloutMemory | None = None
        if isinstance(policy, LSTMActorCritic):
            if game.turn_based:
                raise ValueError("a recurrent learner plays simultaneous-move games only")
            if config.num_envs < config.num_minibatches:
                raise ValueError(
                    f"a recurrent learner's minibatches are whole environments: num_envs "
                    f"({config.num_envs}) must be at least num_minibatches "
                    f"({config.num_minibatches})"
                )
            self.memory = RolloutMemory(policy, config.num_envs)
        #: The learner's rollout calls, bound once (the rollout's hot path): sampled actions,
        #: log-probabilities and values; V of observations (of environments ``rows``).
        self._act: Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor, torch.Tensor]]
        self._value: Callable[[torch.Tensor, np.ndarray | None], torch.Tensor]
        if self.memory is not None:
            self._act, self._value = self.memory.act, self.memory.value
        else:
            assert isinstance(policy, ActorCritic)
            network = policy
            self._act = network.act
            self._value = lambda obs, rows: network.value(obs)
        self.config = config
        self.seed = seed
        self.extensions = list(extensions)
        #: The update's current epoch (0-based), for extensions whose term depends on it.
        self.epoch = 0
        #: Seconds each extension spent in :meth:`Extension.shape_rewards` in the last
        #: ``collect`` (which counts them in its own time; ``train`` moves them to the extension).
        self.shaping_seconds: dict[str, float] = {}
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
        # Adam (Kingma & Ba 2015) with eps 1e-5 as in CleanRL, over one flat buffer: the same
        # numbers as torch.optim.Adam(foreach=True), at a fraction of its per-tensor overhead.
        self.optimizer = FlatAdam(params, lr=config.learning_rate, eps=1e-5)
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
        #: A turn-based game: the learner moves on some plies only (``game.to_act()``); the
        #: buffer's ``acting`` and ``opp_acting`` say which, GAE runs over its own moves and the
        #: update trains on them alone.
        self.turn_based = game.turn_based
        if self.turn_based:
            for name in ("acting", "opp_acting"):
                self.buffer.allocate(name, dtype=torch.bool)
        self.iteration = 0
        self.global_step = 0
        self.stats = EpisodeStats()
        self._episode_return = np.zeros(config.num_envs)
        self._episode_length = np.zeros(config.num_envs, dtype=np.int64)
        self.obs: np.ndarray
        self.opp_obs: np.ndarray
        self._resumed_metrics: dict[str, Any] = {}
        # Time spent before this call (from the checkpoint; None: not recorded there) and the
        # running call's start and phase seconds, which save_checkpoint adds to it.
        self._earlier: dict[str, Any] | None = {"wall_s": 0.0, "seconds": {}}
        self._call: tuple[float, dict[str, float]] | None = None

    # -- seeding and checkpoints -----------------------------------------------------------

    def _restart_streams(self) -> None:
        """Reset the game and reseed every random stream from (seed, iteration)."""
        it = self.iteration
        obs = self.game.reset(_derive_seed(self.seed, it, 0))
        self.obs, self.opp_obs = obs[self.seat], obs[1 - self.seat]
        self.opponents.reseed(_derive_seed(self.seed, it, 1))
        torch.manual_seed(_derive_seed(self.seed, it, 2))
        if self.memory is not None:
            self.memory.forget()
        for ext in self.extensions:
            ext.on_game_reset(self)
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
            "format": CHECKPOINT_FORMAT,
            "identity": self._identity(),
            "iteration": self.iteration,
            "global_step": self.global_step,
            "policy": self.policy.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "extensions": {ext.name: ext.state_dict() for ext in self.extensions},
            # A run resumed at its end reports the same last metrics as an uninterrupted one.
            "last_metrics": json.dumps(last_metrics or {}),
            # null: the time before a resume is unknown, and stays so when resumed again.
            "elapsed": json.dumps(self._elapsed()),
        }
        checkpoint.save(path, state)

    def _elapsed(self) -> dict[str, Any] | None:
        """The run's wall and phase seconds so far (None if time before a resume is unknown)."""
        if self._earlier is None:
            return None
        wall, seconds = float(self._earlier["wall_s"]), dict(self._earlier["seconds"])
        if self._call is not None:
            start, spent = self._call
            wall += time.perf_counter() - start
            for name, value in spent.items():
                seconds[name] = seconds.get(name, 0.0) + value
        return {"wall_s": wall, "seconds": seconds}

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
        _check_records(state)

    def _load_checkpoint(self) -> int | None:
        path = self.checkpoint_path()
        if not (self.resume and path is not None):
            return None
        state = checkpoint.load(path, self._check_state)
        if state is None:
            return None
        state = upgrade("checkpoint", state, path)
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
        self._resumed_metrics = _json_record(state, "last_metrics") or {}
        # The time spent before the checkpoint; None: unknown (its "elapsed" is null).
        self._earlier = _json_record(state, "elapsed")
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
        """Play one rollout and fill the buffer, ``advantages`` and ``returns`` included.

        ``rewards`` are the game's rewards as they are; the bootstrap of an episode truncated at
        step t is V(its true last observation), stored in ``final_values[t]`` and added by
        :func:`~robustrl.rl.gae.compute_gae` as ``gamma * final_values[t]``.
        """
        # Outside inference mode: fields an extension allocates here take part in its loss.
        for ext in self.extensions:
            ext.on_rollout_start(self)
        with torch.inference_mode():
            last_values = self._rollout()
        self.shaping_seconds = {}
        for ext in self.extensions:
            began = time.perf_counter()
            ext.shape_rewards(self)
            self.shaping_seconds[ext.name] = time.perf_counter() - began
        f = self.buffer.fields
        episodes = (f["rewards"], f["values"], f["terminated"], f["truncated"], f["final_values"])
        discount = (self.config.gamma, self.config.gae_lambda)
        if self.turn_based:  # over the learner's own moves
            advantages, returns = compute_turn_gae(*episodes, last_values, f["acting"], *discount)
        else:
            advantages, returns = compute_gae(*episodes, last_values, *discount)
        f["advantages"].copy_(advantages)
        f["returns"].copy_(returns)

    def _rollout(self) -> torch.Tensor:
        """Play the rollout into the buffer; returns V of the observations after its last step."""
        buf, seat, memory = self.buffer, self.seat, self.memory
        no_bootstrap = torch.zeros(self.config.num_envs)
        if memory is not None:
            memory.begin()
        for t in range(self.config.num_steps):
            if self.turn_based:
                turns = self.game.to_act()
                assert turns is not None, "a turn-based game says whose turn it is"
                buf.store("acting", t, turns[seat])
                buf.store("opp_acting", t, turns[1 - seat])
            obs = torch.as_tensor(self.obs)
            action, logprob, value = self._act(obs)
            opp_actions = self.opponents.act(self.opp_obs)
            act = action.numpy()
            pair = (act, opp_actions) if seat == 0 else (opp_actions, act)
            result = self.game.step(*pair)
            final_values = no_bootstrap
            if result.truncated.any():
                rows = np.flatnonzero(result.truncated)
                final_values = torch.zeros(self.config.num_envs)
                last = torch.as_tensor(result.final_obs[seat][rows])
                final_values[rows] = self._value(last, rows)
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
            if memory is not None:
                memory.ended(result.done)
            self.obs, self.opp_obs = result.obs[seat], result.obs[1 - seat]
            self.global_step += self.config.num_envs
        return self._value(torch.as_tensor(self.obs), None)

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
        """The PPO update on the current buffer (as CleanRL's); returns its diagnostics.

        ``update_epochs`` passes over the rollout, each in a fresh random order
        (``torch.randperm``), cut into minibatches of ``batch_size // num_minibatches`` samples
        (the last one may be smaller); one Adam step on :meth:`minibatch_loss` per minibatch,
        after clipping the global gradient norm to ``max_grad_norm``. With ``target_kl`` the
        update stops after the first minibatch whose approximate KL exceeds it.

        The diagnostics: the learning rate, the mean over minibatches of ``pg_loss``,
        ``v_loss``, ``entropy``, ``clipfrac`` and every extension log (as ``<name>/<key>``),
        the ``approx_kl`` of the last minibatch, and the ``explained_variance`` of the
        rollout's returns by its values, ``1 - Var[R - V] / Var[R]`` (NaN when ``Var[R] = 0``).
        In a turn-based game only the learner's own moves are samples (the minibatches are
        ``num_minibatches`` parts of them).
        """
        cfg, policy = self.config, self.policy
        frac = 1.0 - self.iteration / self.num_iterations
        lr = cfg.learning_rate * frac if cfg.anneal_lr else cfg.learning_rate
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        flat = {
            name: self.buffer.flat(name) for name in self.buffer.fields if name not in ROLLOUT_ONLY
        }
        samples = self.batch_size
        if self.turn_based:  # the learner's own moves only
            rows = flat["acting"].nonzero().squeeze(1)
            flat = {name: tensor[rows] for name, tensor in flat.items()}
            samples = len(rows)
        optimizer = self.optimizer
        logs: dict[str, list[float]] = {}
        clipfracs, approx_kl = [], 0.0
        stop = False
        for epoch in range(cfg.update_epochs):
            self.epoch = epoch
            for index, batch in enumerate(self._minibatches(flat, samples)):
                mb = self.minibatch_loss(batch)
                if epoch == 0 and index == 0:  # once per update: the gradient diagnostics
                    logs.update({k: [v] for k, v in self._gradient_logs(mb.terms).items()})
                optimizer.zero_grad()
                mb.loss.backward()
                optimizer.clip_grad_norm_(cfg.max_grad_norm)
                optimizer.step()
                approx_kl = mb.approx_kl
                clipfracs.append(mb.clipfrac)
                for key, value in mb.logs.items():
                    logs.setdefault(key, []).append(value)
                if cfg.target_kl is not None and approx_kl > cfg.target_kl:
                    stop = True
                    break
            if stop:
                break
        # Unshuffled, for the diagnostics.
        explained = explained_variance(flat["values"], flat["returns"])
        out = {key: float(np.mean(v)) for key, v in logs.items()}
        out.update(
            learning_rate=lr,
            approx_kl=approx_kl,
            clipfrac=float(np.mean(clipfracs)) if clipfracs else 0.0,
            explained_variance=explained,
        )
        # A frozen actor keeps its normalizer too: new statistics would change its actions.
        normalizer = policy.normalizer
        if isinstance(normalizer, RunningNorm) and not self.frozen_actor:
            normalizer.update(flat["obs"])
        return out

    def _minibatches(
        self, flat: dict[str, torch.Tensor], samples: int
    ) -> Iterator[dict[str, torch.Tensor]]:
        """One epoch's minibatches, in a fresh random order.

        Feed-forward: ``num_minibatches`` slices of the shuffled samples. Recurrent: the
        environments shuffled and cut into ``num_minibatches`` sets, each minibatch all T steps
        of its environments (step-major), with their first memory (:data:`MEMORY`) and where
        their episodes ended (:data:`EPISODE_ENDS`).
        """
        cfg = self.config
        if self.memory is None:
            minibatch_size = max(1, samples // cfg.num_minibatches)
            order = torch.randperm(samples)
            # One gather per epoch; each minibatch is then a view of a slice of it.
            shuffled = {name: tensor[order] for name, tensor in flat.items()}
            for start in range(0, samples, minibatch_size):
                yield {
                    name: tensor[start : start + minibatch_size]
                    for name, tensor in shuffled.items()
                }
            return
        fields, steps = self.buffer.fields, cfg.num_steps
        ends = fields["terminated"] | fields["truncated"]
        memory = self.memory.start.stacked()
        per_batch = max(1, cfg.num_envs // cfg.num_minibatches)
        order = torch.randperm(cfg.num_envs)
        for start in range(0, cfg.num_envs, per_batch):
            envs = order[start : start + per_batch]
            batch = {
                name: fields[name][:, envs].reshape(steps * len(envs), *fields[name].shape[2:])
                for name in flat
            }
            batch[EPISODE_ENDS] = ends[:, envs].reshape(-1)
            batch[MEMORY] = memory[:, envs]
            yield batch

    def _gradient_logs(self, terms: dict[str, torch.Tensor]) -> dict[str, float]:
        """Actor-gradient norms of PPO's objective and of each measured extension's term."""
        measured = [e for e in self.extensions if e.measure_gradients and e.name in terms]
        if not measured or "ppo" not in terms:
            return {}
        params = [p for n, p in self.policy.named_parameters() if not n.startswith("critic")]

        def flat_grad(term: torch.Tensor) -> torch.Tensor:
            grads = torch.autograd.grad(term, params, retain_graph=True, allow_unused=True)
            pairs = zip(grads, params, strict=True)
            flat = [(p.new_zeros(p.shape) if g is None else g).reshape(-1) for g, p in pairs]
            return torch.cat(flat)

        ppo = flat_grad(terms["ppo"])
        ppo_norm = float(ppo.norm())
        out = {"grad_norm_ppo": ppo_norm}
        for ext in measured:
            g = flat_grad(terms[ext.name])
            norm = float(g.norm())
            out[f"{ext.name}/grad_norm"] = norm
            out[f"{ext.name}/grad_ratio"] = norm / ppo_norm if ppo_norm > 0 else float("nan")
            denom = norm * ppo_norm
            out[f"{ext.name}/grad_cosine"] = float(g @ ppo) / denom if denom > 0 else float("nan")
        return out

    def minibatch_loss(self, batch: dict[str, torch.Tensor]) -> MinibatchLoss:
        """PPO's loss on one minibatch (Schulman et al. 2017, Eq. 9), plus the extensions' terms.

        :param batch: every buffer field, flattened and indexed by the minibatch; this adds
            ``batch["head"]``, the actor's raw output, for the extensions.
        :return: the loss to minimize, ``-L^CLIP + c1 L^VF - c2 S`` (the value term alone for
            a frozen actor) plus every extension's term, with the minibatch's diagnostics.
        """
        cfg = self.config
        newlogprob, entropy, newvalue, head = self._evaluate(batch)
        batch["head"] = head  # the actor's output, for extensions' loss terms
        logratio = newlogprob - batch["logprobs"]
        ratio = logratio.exp()  # r_t(theta) = pi_theta(a_t | s_t) / pi_old(a_t | s_t)
        with torch.no_grad():
            approx_kl = float(((ratio - 1) - logratio).mean())  # Schulman's k3 estimator
            clipfrac = float(((ratio - 1.0).abs() > cfg.clip_coef).float().mean())
        adv = normalize(batch["advantages"]) if cfg.norm_adv else batch["advantages"]
        pg_loss = clipped_surrogate(adv, ratio, cfg.clip_coef)  # -L^CLIP (Eq. 7)
        # L^VF; with clip_vloss, clipped around the rollout's values (OpenAI Baselines' ppo2)
        v_loss = value_loss(
            newvalue,
            batch["values"],
            batch["returns"],
            cfg.clip_coef if cfg.clip_vloss else None,
        )
        entropy_loss = entropy.mean()  # the entropy bonus S
        terms: dict[str, torch.Tensor] = {}
        if self.frozen_actor:  # a value warm-up: only the critic learns
            loss = v_loss * cfg.vf_coef
        else:
            terms["ppo"] = pg_loss - cfg.ent_coef * entropy_loss
            loss = terms["ppo"] + cfg.vf_coef * v_loss  # -(Eq. 9)
        logs: dict[str, float] = {}
        for ext in self.extensions:
            extra = ext.loss(self, batch)
            if extra is not None:
                term, term_logs = extra
                terms[ext.name] = term
                loss = loss + term
                logs.update({f"{ext.name}/{key}": value for key, value in term_logs.items()})
        logs.update(
            pg_loss=float(pg_loss.detach()),
            v_loss=float(v_loss.detach()),
            entropy=float(entropy_loss.detach()),
        )
        return MinibatchLoss(loss, approx_kl, clipfrac, logs, terms)

    def _evaluate(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, ...]:
        """The learner's log-probabilities, entropies, values and raw outputs on a minibatch."""
        policy = self.policy
        if isinstance(policy, LSTMActorCritic):
            start = Memory.unstack(batch[MEMORY])
            return evaluate_sequences(
                policy, batch["obs"], batch["actions"], batch[EPISODE_ENDS], start
            )
        return policy.evaluate_with_head(batch["obs"], batch["actions"])

    # -- the loop --------------------------------------------------------------------------

    def train(self, progress: Any = None) -> TrainResult:
        """Run (or resume) training to ``total_timesteps``; returns a summary."""
        if self.run_dir is not None:
            ensure_dir(self.run_dir)
        resumed = self._load_checkpoint()
        if resumed is None and self.run_dir is not None:
            write_text(self.run_dir / METRICS, "")
        events = (
            EventLog.open(self.run_dir, read_json_lines(self.run_dir / METRICS))
            if self.run_dir is not None
            else None
        )
        start_step, start = self.global_step, time.perf_counter()
        metrics: dict[str, Any] = dict(self._resumed_metrics)
        seconds = dict.fromkeys(["rollout", "update", *(ext.name for ext in self.extensions)], 0.0)
        self._call = (start, seconds)
        while self.iteration < self.num_iterations:
            if self.iteration % self.checkpoint_every == 0 or self.iteration == resumed:
                self._restart_streams()
            tick = time.perf_counter()
            self.stats = EpisodeStats()
            self.policy.eval()
            self.collect()
            rollout_s = time.perf_counter() - tick
            for name, spent in self.shaping_seconds.items():
                seconds[name] += spent
                rollout_s -= spent
            ext_logs: dict[str, float] = {}
            for ext in self.extensions:
                began = time.perf_counter()
                ext_logs.update(ext.on_rollout_end(self))
                seconds[ext.name] += time.perf_counter() - began
            self.policy.train()
            began = time.perf_counter()
            update_logs = self.update()
            update_s = time.perf_counter() - began
            self.iteration += 1
            elapsed = time.perf_counter() - tick
            seconds["rollout"] += rollout_s
            seconds["update"] += update_s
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
                "update_sps": round(self.batch_size / update_s),
                **update_logs,
                **ext_logs,
            }
            for ext in self.extensions:
                began = time.perf_counter()
                ext.on_iteration(self, metrics)
                seconds[ext.name] += time.perf_counter() - began
            if self.run_dir is not None:
                append_line(self.run_dir / METRICS, json.dumps(metrics))
            if events is not None:
                events.add(metrics)
            if self.iteration % self.checkpoint_every == 0 or self.iteration == self.num_iterations:
                self.save_checkpoint(metrics)
            if progress is not None:
                progress(metrics, self)
        if events is not None:
            events.close()
        wall = time.perf_counter() - start
        done_steps = self.global_step - start_step
        so_far = self._elapsed()
        self._call = None
        total: dict[str, Any] = (
            so_far if so_far is not None else {"wall_s": wall, "seconds": seconds}
        )
        return TrainResult(
            self.global_step,
            self.iteration,
            total["wall_s"],
            done_steps / wall if wall > 0 else 0.0,
            resumed,
            metrics,
            {k: round(v, 3) for k, v in total["seconds"].items()},
            done_steps,
            wall_complete=so_far is not None,
        )
