"""The runtime monitor: a fitted detector watching a batch of environments step by step."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from robustrl.detection.detector import Detector, check_victim, load_detector
from robustrl.detection.features import FeatureExtractor
from robustrl.errors import ArtifactError, InputFileError
from robustrl.policies.actor_critic import ActorCritic
from robustrl.policies.recurrent import LSTMActorCritic, Trainable
from robustrl.specs import GameSpec, PolicyRef, recorded_policy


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

    Nothing in the detector's files is trusted: the victim and game it records are loaded as an
    untrusted spec would be (built-in games, files that run no code). A detector of an external
    game or a code-running victim needs the caller's own ``game=`` (with ``trust: true``) and
    ``victim=``.

    The same API serves every ``detection.method``. Value surprise reads the victim's critic
    (the victim is loaded as for activations) and keeps each environment's running maximum of
    the value; opponent competence scores the opponent: pass ``opponent_obs=`` (n_envs,
    opponent obs_dim) and ``opponent_actions=`` (the actions the game applied) to ``update``,
    and load it with its reference policy (``reference=``, or the one it records, whose
    weights file must have the recorded sha256).

    ``reset(env_mask)`` resets the CUSUM of the environments where ``env_mask`` is True (a
    boolean array of shape (n_envs,), or indices); ``reset()`` resets them all.

    A verdict on a player over several games (:class:`~robustrl.detection.players.PlayerWatch`)
    reads each finished episode's score: ``episode_scores()``, the mean per-step score of each
    environment's episode so far, read before ``reset``::

        watch = PlayerWatch.of(monitor.detector, games=8)
        ...
        for env in np.flatnonzero(result.done):
            if watch.add(monitor.episode_scores()[env]):   # one watch per player
                ...
        monitor.reset(result.done)
    """

    def __init__(
        self,
        detector: Detector,
        network: Trainable | None = None,
        reference: ActorCritic | None = None,
    ) -> None:
        self.detector = detector
        self.network = network
        self.extractor = FeatureExtractor(detector.layout, network, reference)
        self.cusum: np.ndarray | None = None
        self.flagged: np.ndarray | None = None
        self.running: np.ndarray | None = None
        self.totals: np.ndarray | None = None  # per environment: the episode's summed score
        self.steps: np.ndarray | None = None  # and its steps

    @classmethod
    def load(
        cls,
        path: str | Path,
        victim: PolicyRef | str | Trainable | None = None,
        load_victim: bool = True,
        game: GameSpec | str | None = None,
        reference: PolicyRef | str | ActorCritic | None = None,
    ) -> Monitor:
        """The monitor of the detector at ``path`` (its folder, JSON or safetensors file).

        ``victim``: a policy reference (checked against the recorded sha256 and loaded when the
        detector reads activations) or a robustrl network. Without it, a detector that reads
        activations loads the victim reference it records, unless ``load_victim`` is False (then
        every ``update`` must pass ``activations``). ``game``: the game to load the victim on
        (it must be the one the detector was fitted on); without it, the recorded game, which
        must then be a built-in one (a file cannot grant an external game trust).
        ``reference`` (competence detectors): the reference policy, a reference (checked
        against the recorded sha256) or a robustrl network; without it, the recorded one.
        """
        ref = victim if isinstance(victim, (PolicyRef, str)) else None
        game_spec = GameSpec.model_validate(game) if isinstance(game, str) else game
        detector = load_detector(
            path, victim=ref, game_id=game_spec.id if game_spec is not None else None
        )
        network = victim if isinstance(victim, (ActorCritic, LSTMActorCritic)) else None
        if detector.layout.needs_network and network is None and (ref or load_victim):
            network = _load_network(detector, ref or detector.victim["ref"], Path(path), game_spec)
        if network is not None:
            widths = list(network.arch.hidden_sizes)
            want = [size for name, size in detector.layout.blocks if name != "observation"]
            if detector.layout.uses_activations and widths != want:
                raise InputFileError(
                    f"{path}: the detector reads hidden layers of widths {want}, the victim "
                    f"network has {widths}"
                )
        reference_net = reference if isinstance(reference, ActorCritic) else None
        if detector.method == "competence" and reference_net is None:
            recorded = detector.reference or {}
            if isinstance(reference, (PolicyRef, str)):
                chosen: PolicyRef | str = reference
            else:  # the file's own record: a zoo agent or weights, never code
                chosen = _recorded_reference(recorded.get("ref"), Path(path))
            check_victim(chosen, recorded, Path(path), what="reference policy")
            loaded = _load_network(
                detector, chosen, Path(path), game_spec, seat=int(recorded.get("seat", 0))
            )
            if not isinstance(loaded, ActorCritic):
                raise InputFileError(
                    f"{path}: the competence reference {chosen} is a recurrent (LSTM) policy; a "
                    "reference scores each step on its own, so it must be feed-forward"
                )
            reference_net = loaded
        return cls(detector, network, reference_net)

    @property
    def threshold(self) -> float:
        """The alarm threshold h of the CUSUM."""
        return self.detector.cusum.h

    def update(
        self,
        obs: np.ndarray,
        activations: np.ndarray | Sequence[np.ndarray] | None = None,
        opponent_obs: np.ndarray | None = None,
        opponent_actions: np.ndarray | None = None,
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
            self.running = None
            self.totals = np.zeros(len(obs))
            self.steps = np.zeros(len(obs), dtype=np.int64)
        assert self.flagged is not None and self.totals is not None and self.steps is not None
        features = self.extractor(obs, activations, opponent_obs, opponent_actions)
        scores, self.running = self.detector.stream_scores(features, self.running)
        cusum = self.detector.cusum
        self.cusum = np.maximum(0.0, self.cusum + scores - (cusum.mu + cusum.kappa))
        alarms = self.cusum > cusum.h
        self.flagged |= alarms
        self.totals += scores
        self.steps += 1
        return scores, alarms

    def episode_scores(self) -> np.ndarray:
        """Each environment's episode score so far: its mean per-step score since its last
        reset (NaN before its first step); shape (n_envs,)."""
        if self.totals is None or self.steps is None:
            return np.zeros(0)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.steps > 0, self.totals / np.maximum(self.steps, 1), np.nan)

    def reset(self, env_mask: np.ndarray | Sequence[int] | None = None) -> None:
        """Reset the CUSUM (and ``flagged``) of the environments in ``env_mask`` (all: None);
        a recurrent victim's features start again from an empty memory there, as the victim
        does where its episode ends."""
        if self.cusum is None or self.flagged is None:
            self.extractor.forget()
            return
        if env_mask is None:
            self.extractor.forget()
        else:
            ended = np.zeros(len(self.cusum), dtype=bool)
            ended[np.asarray(env_mask)] = True
            self.extractor.episodes_ended(ended)
        mask = slice(None) if env_mask is None else np.asarray(env_mask)
        self.cusum[mask] = 0.0
        self.flagged[mask] = False
        if self.totals is not None and self.steps is not None:
            self.totals[mask] = 0.0
            self.steps[mask] = 0
        if self.running is not None:
            self.running[mask] = np.nan


def recorded_game(detector: Detector, path: Path) -> GameSpec:
    """The game a detector records, validated as an untrusted spec: its own ``trust`` is
    ignored, so an import path (code) is refused; InputFileError naming the file."""
    from pydantic import ValidationError

    data = {k: v for k, v in detector.game.items() if k != "trust"}
    try:
        return GameSpec.model_validate(data)
    except ValidationError as exc:
        message = exc.errors(include_url=False)[0]["msg"].removeprefix("Value error, ")
        raise InputFileError(
            f"{path}: game: {message} (a detector file cannot grant trust: pass the game "
            "from your own spec, e.g. Monitor.load(path, game=GameSpec(id=..., trust=True)))"
        ) from None


def _load_network(
    detector: Detector,
    ref: PolicyRef | str,
    path: Path,
    game: GameSpec | None,
    seat: int | None = None,
) -> Trainable:
    from robustrl.games import make
    from robustrl.policies.io import load_policy

    spec = game if game is not None else recorded_game(detector, path)
    seat = int(detector.victim.get("seat", 0)) if seat is None else seat
    with make(spec, num_envs=1) as built:
        loaded = load_policy(ref, built, seat)
    if loaded.trainable is None:
        raise InputFileError(
            f"{path}: the detector reads a robustrl network, but {loaded.ref} exposes none"
        )
    return loaded.trainable


def _recorded_reference(ref: object, path: Path) -> PolicyRef:
    """The competence reference a detector records: a zoo agent or robustrl's safetensors
    weights (checked as a run's recorded policy), never code; InputFileError otherwise."""
    text = str(ref)
    if text.startswith("zoo:"):
        return PolicyRef(ref=text)
    try:
        return recorded_policy(text, path)
    except ArtifactError as exc:
        raise InputFileError(str(exc)) from None
