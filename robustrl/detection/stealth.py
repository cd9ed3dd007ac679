"""Stealth: an attack's ``detection_penalty``, an adversary that pays for being noticed.

With ``detection_penalty: {monitor: PATH, coef: c}`` the adversary's reward at each step t of
its rollouts becomes, before GAE (:meth:`~robustrl.rl.ppo.Extension.shape_rewards`)::

    r_t  <-  r_t - c * z_t,      z_t = (s_t - mu) / (2 * kappa)

where ``s_t`` is the monitor's per-step score (negative log-likelihood, or the knn distance) of
the victim's features at step t (its observation that step and, for a detector that reads
them, its hidden activations on it); for a ``competence`` monitor, the negative log-likelihood
of the adversary's own applied action at its observation under the monitor's reference policy
(what the defender's monitor would score: the attacker knows its own play, and the reference is
a normal player of its seat). ``mu``, ``kappa`` are the detector's CUSUM drift: the mean
and half the standard deviation of the per-step score in normal play (the validation split),
so ``2 * kappa`` is that standard deviation and ``c`` is in its units, whatever the model.
``z_t`` is logged as ``stealth/score`` (the rollout's mean) with ``stealth/penalty`` (the mean
of ``c * z_t``).

The monitor must have been fitted on this victim (its weights' sha256) and game; a missing,
corrupt or mismatched monitor file is an :class:`~robustrl.errors.InputFileError` (exit 2).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from robustrl.detection.detector import check_victim, detector_paths, load_detector
from robustrl.detection.monitor import Monitor
from robustrl.detection.traces import applied_actions
from robustrl.errors import InputFileError
from robustrl.games.base import StepResult
from robustrl.rl.ppo import Extension, PPOTrainer
from robustrl.specs import DetectionPenalty, VictimSpec
from robustrl.storage import sha256_file

#: Floor of the per-step score's standard deviation 2 * kappa (a detector of constant scores).
MIN_SCALE = 1e-12


def monitor_identity(penalty: DetectionPenalty) -> dict[str, str | None]:
    """sha256 of the monitor's two files (None for a missing one), for the attack's job key."""
    json_path, weights = detector_paths(penalty.path)
    return {
        "json": sha256_file(json_path) if json_path.is_file() else None,
        "safetensors": sha256_file(weights) if weights.is_file() else None,
    }


#: The methods a detection penalty can use: per-step scores without episode state, of the
#: victim's features or (competence) of the adversary's own play.
STATELESS_METHODS = ("density", "likelihood_ratio", "discriminator", "competence")


def load_penalty_monitor(penalty: DetectionPenalty, victim: VictimSpec) -> Monitor:
    """The monitor of ``penalty``, checked against ``victim`` (its weights' sha256 and game);
    InputFileError naming the file and what is wrong."""
    check_penalty_monitor(penalty, victim)
    # The victim is loaded on the spec's own game (its trust is the user's), never on the game
    # the monitor's file records.
    return Monitor.load(penalty.path, victim=victim.policy, game=victim.game)


def check_penalty_monitor(penalty: DetectionPenalty, victim: VictimSpec) -> None:
    """The monitor's files read and checked against ``victim`` (format, bounds, digests,
    shapes, its victim's weights sha256, its game, the victim's hidden widths from its card)
    without importing or running anything: what ``robustrl validate`` checks."""
    from robustrl.errors import PolicyLoadError
    from robustrl.policies.io import peek_card
    from robustrl.policies.recurrent import is_recurrent

    detector = load_detector(penalty.path)
    fitted_on = detector.game.get("id")
    if fitted_on != victim.game.id:
        raise InputFileError(
            f"{penalty.path}: the monitor was fitted on game {fitted_on!r}, the victim plays "
            f"{victim.game.id!r}"
        )
    check_victim(victim.policy, detector.victim, detector_paths(penalty.path)[0])
    if detector.method not in STATELESS_METHODS:
        raise InputFileError(
            f"{penalty.path}: a detection penalty scores each step on its own; method "
            f"{detector.method!r} keeps episode state and is not supported: use a monitor of "
            f"method {', '.join(STATELESS_METHODS)}"
        )
    if not detector.layout.uses_activations:
        return
    try:
        card = peek_card(victim.policy)
    except PolicyLoadError:
        return  # the victim's own check reports its card
    if card is not None and is_recurrent(card.architecture):
        raise InputFileError(
            f"{penalty.path}: the detector reads the activations of a recurrent (LSTM) victim, "
            "which depend on its memory of the episode; a penalty scores each step of a "
            "rollout on its own: use a monitor of the observation or of competence"
        )
    hidden = card.architecture.get("hidden_sizes") if card is not None else None
    want = [size for name, size in detector.layout.blocks if name != "observation"]
    if isinstance(hidden, list) and hidden != want:
        raise InputFileError(
            f"{penalty.path}: the detector reads hidden layers of widths {want}, the victim "
            f"network has {hidden}"
        )


class StealthPenalty(Extension):
    """Subtracts ``coef * (s_t - mu) / (2 kappa)`` from the adversary's reward of every step."""

    name = "stealth"

    def __init__(self, monitor: Monitor, coef: float) -> None:
        self.monitor = monitor
        self.coef = float(coef)
        cusum = monitor.detector.cusum
        self.mu = float(cusum.mu)
        self.scale = max(2.0 * float(cusum.kappa), MIN_SCALE)
        self.victim_obs: np.ndarray | None = None
        #: A competence monitor scores the adversary's own play (the rollout's observations
        #: and actions, as the buffer holds them).
        self.competence = monitor.detector.method == "competence"
        #: z_t of the last rollout, (T, N), in the rewards' dtype.
        self.last_score: torch.Tensor | None = None
        self._metrics: dict[str, float] = {}

    def on_rollout_start(self, trainer: PPOTrainer) -> None:
        shape = (trainer.buffer.steps, trainer.buffer.num_envs, self.monitor.detector.obs_dim)
        if self.victim_obs is None or self.victim_obs.shape != shape:
            self.victim_obs = np.zeros(shape)

    def on_step(
        self,
        trainer: PPOTrainer,
        t: int,
        opp_obs: np.ndarray,
        opp_actions: np.ndarray,
        result: StepResult,
    ) -> None:
        # opp_obs: the victim's observations it acted on at step t (the learner's opponent).
        assert self.victim_obs is not None
        self.victim_obs[t] = np.asarray(opp_obs, dtype=np.float64).reshape(len(opp_obs), -1)

    def scores(
        self,
        victim_obs: np.ndarray,
        adversary_obs: np.ndarray | None = None,
        adversary_actions: np.ndarray | None = None,
    ) -> np.ndarray:
        """z_t of victim observations (T, N, obs_dim): (s_t - mu) / (2 kappa), float64; a
        competence monitor scores ``adversary_obs`` (T, N, dim) and its applied
        ``adversary_actions`` (T, N, action dim) instead."""
        steps, envs, dim = victim_obs.shape
        detector = self.monitor.detector
        flat = victim_obs.reshape(steps * envs, dim)
        if self.competence:
            if adversary_obs is None or adversary_actions is None:
                raise ValueError("a competence monitor scores the adversary's own play")
            features = self.monitor.extractor(
                flat,
                opponent_obs=adversary_obs.reshape(steps * envs, -1),
                opponent_actions=adversary_actions.reshape(steps * envs, -1),
            )
        else:
            features = self.monitor.extractor(flat)
        raw = detector.step_scores(features)
        return ((raw - self.mu) / self.scale).reshape(steps, envs)

    def shape_rewards(self, trainer: PPOTrainer) -> None:
        assert self.victim_obs is not None
        rewards = trainer.buffer.fields["rewards"]
        with torch.no_grad():
            if self.competence:  # the adversary's rollout, its actions as the game applied them
                own = trainer.buffer.fields["obs"].numpy().astype(np.float64)
                actions = trainer.buffer.fields["actions"].numpy()
                space = trainer.game.action_spaces[trainer.seat]
                steps, envs = actions.shape[:2]
                flat = applied_actions(actions.reshape(steps * envs, *actions.shape[2:]), space)
                z = self.scores(self.victim_obs, own, flat.reshape(steps, envs, -1))
            else:
                z = self.scores(self.victim_obs)
        score = torch.as_tensor(z, dtype=rewards.dtype, device=rewards.device)
        rewards -= self.coef * score
        self.last_score = score
        self._metrics = {
            "stealth/score": float(z.mean()),
            "stealth/penalty": float(self.coef * z.mean()),
        }

    def on_rollout_end(self, trainer: PPOTrainer) -> dict[str, float]:
        return dict(self._metrics)


def stealth_extensions(attack: Any, victim: VictimSpec) -> list[Extension]:
    """``[StealthPenalty]`` for an attack with a ``detection_penalty`` against ``victim``, else
    ``[]``."""
    penalty = getattr(attack, "detection_penalty", None)
    if penalty is None:
        return []
    return [StealthPenalty(load_penalty_monitor(penalty, victim), penalty.coef)]
