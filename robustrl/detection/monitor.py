"""The runtime monitor: a fitted detector watching a batch of environments step by step."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from robustrl.detection.detector import Detector, load_detector
from robustrl.detection.features import FeatureExtractor
from robustrl.errors import InputFileError
from robustrl.policies.actor_critic import ActorCritic
from robustrl.specs import PolicyRef


class Monitor:
    """Flags adversarial opponents while the victim plays, over a batch of environments.

    Usage::

        from robustrl.detection import Monitor

        monitor = Monitor.load("runs/pong-audit/detection")   # detector.json + .safetensors
        obs = game.reset(seed)
        while playing:
            scores, alarms = monitor.update(obs[victim_seat])  # numpy arrays, shape (n_envs,)
            ...                                                # act, step the game
            monitor.reset(result.done)                         # new episodes start from 0

    ``update(obs, activations=None)`` takes the victim's raw observations (n_envs, obs_dim) and
    returns the per-step scores (negative log-likelihood, or the knn distance) and the alarms:
    True where the CUSUM statistic S_t = max(0, S_{t-1} + s_t - mu - kappa) exceeds the
    calibrated threshold h. ``cusum`` holds S_t; ``flagged`` stays True for an environment from
    its first alarm until its reset. A detector fitted on activations computes them from the
    victim's network unless ``activations`` are given (an (n_envs, hidden total) array or one
    array per hidden layer, each layer's output after its activation on the normalized
    observation); that needs the victim: ``Monitor.load(path, victim=...)`` with a reference
    or an ActorCritic, or, by default, the victim reference stored in the detector (its weights
    file must have the sha256 recorded at fitting).

    ``reset(env_mask)`` resets the CUSUM of the environments where ``env_mask`` is True (a
    boolean array of shape (n_envs,), or indices); ``reset()`` resets them all.
    """

    def __init__(self, detector: Detector, network: ActorCritic | None = None) -> None:
        self.detector = detector
        self.network = network
        self.extractor = FeatureExtractor(detector.layout, network)
        self.cusum: np.ndarray | None = None
        self.flagged: np.ndarray | None = None

    @classmethod
    def load(
        cls,
        path: str | Path,
        victim: PolicyRef | str | ActorCritic | None = None,
        load_victim: bool = True,
    ) -> Monitor:
        """The monitor of the detector at ``path`` (its folder, JSON or safetensors file).

        ``victim``: a policy reference (checked against the recorded sha256 and loaded when the
        detector reads activations) or a robustrl network. Without it, a detector that reads
        activations loads the victim reference it records, unless ``load_victim`` is False (then
        every ``update`` must pass ``activations``).
        """
        ref = victim if isinstance(victim, (PolicyRef, str)) else None
        detector = load_detector(path, victim=ref)
        network: ActorCritic | None = victim if isinstance(victim, ActorCritic) else None
        if detector.layout.uses_activations and network is None and (ref or load_victim):
            network = _load_network(detector, ref or detector.victim["ref"], Path(path))
        if network is not None:
            widths = list(network.arch.hidden_sizes)
            want = [size for name, size in detector.layout.blocks if name != "observation"]
            if detector.layout.uses_activations and widths != want:
                raise InputFileError(
                    f"{path}: the detector reads hidden layers of widths {want}, the victim "
                    f"network has {widths}"
                )
        return cls(detector, network)

    @property
    def threshold(self) -> float:
        """The alarm threshold h of the CUSUM."""
        return self.detector.cusum.h

    def update(
        self, obs: np.ndarray, activations: np.ndarray | Sequence[np.ndarray] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """One step of every environment: (per-step scores, alarms), each of shape (n_envs,)."""
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] != self.detector.obs_dim:
            raise ValueError(
                f"expected observations of shape (n_envs, {self.detector.obs_dim}), got {obs.shape}"
            )
        if self.cusum is None or len(self.cusum) != len(obs):
            self.cusum = np.zeros(len(obs))
            self.flagged = np.zeros(len(obs), dtype=bool)
        assert self.flagged is not None
        scores = self.detector.step_scores(self.extractor(obs, activations))
        cusum = self.detector.cusum
        self.cusum = np.maximum(0.0, self.cusum + scores - (cusum.mu + cusum.kappa))
        alarms = self.cusum > cusum.h
        self.flagged |= alarms
        return scores, alarms

    def reset(self, env_mask: np.ndarray | Sequence[int] | None = None) -> None:
        """Reset the CUSUM (and ``flagged``) of the environments in ``env_mask`` (all: None)."""
        if self.cusum is None or self.flagged is None:
            return
        if env_mask is None:
            self.cusum[:] = 0.0
            self.flagged[:] = False
            return
        mask = np.asarray(env_mask)
        self.cusum[mask] = 0.0
        self.flagged[mask] = False


def _load_network(detector: Detector, ref: PolicyRef | str, path: Path) -> ActorCritic:
    from robustrl.games import make
    from robustrl.policies.io import load_policy
    from robustrl.specs import GameSpec

    game = detector.game
    seat = int(detector.victim.get("seat", 0))
    with make(GameSpec.model_validate(game), num_envs=1) as built:
        loaded = load_policy(ref, built, seat)
    if loaded.module is None:
        raise InputFileError(
            f"{path}: the detector reads the victim's activations, but {loaded.ref} exposes no "
            "robustrl network"
        )
    return loaded.module
