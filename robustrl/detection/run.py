"""``robustrl detect``: fit a detector on the normal pool, calibrate it, score every opponent.

:func:`plan_detection` resolves and loads everything first (the victim, the normal pool, the
held-out regulars and the adversaries: ``detection.adversaries`` and, when the run directory is
an audit run, every adversary its attack stage trained), so bad input fails before anything is
written; :func:`run_detection` then plays, fits and writes ``DIR/detection/``:
``detector.safetensors``, ``detector.json`` and ``result.json``.

Every opponent plays ``detection.episodes`` episodes from the same seeds (``evaluation.seed``).
The normal episodes of each opponent are split by index i: i mod 5 in {0, 1} fit the model,
2 chooses the components (BIC) and gives the CUSUM's mu and kappa, 3 calibrates the threshold h,
and 4 is held out: the AUROC's negatives and each normal opponent's false alarm rate.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

import numpy as np
from pydantic import BaseModel

from robustrl.attacks.victim import resolve_seat
from robustrl.defenses.pools import resolve_pools
from robustrl.detection.collection import collect_episodes
from robustrl.detection.detector import Detector, fit_detector, policy_sha256
from robustrl.detection.features import FeatureExtractor, FeatureLayout, layout_for
from robustrl.detection.metrics import alarm_rate, auroc, auroc_interval, time_to_detection
from robustrl.errors import ArtifactError, PolicyLoadError, RunDirError, SpecError
from robustrl.evaluation.matches import evaluation_game
from robustrl.games.scripted import SCRIPTED, scripted_player
from robustrl.policies.io import LoadedPolicy, load_policy
from robustrl.results import (
    AttackResult,
    DetectionResult,
    DetectionRole,
    DetectorSummary,
    OpponentDetection,
)
from robustrl.specs import AuditSpec, DetectionSpec, PolicyRef
from robustrl.storage import notice, read_json, write_json

ModelT = TypeVar("ModelT", bound=BaseModel)

#: Most normal steps the density model is fitted on (a seeded subsample beyond).
MAX_FIT_STEPS = 20_000
#: Folder of the detection's files in the run directory.
DETECTION_DIR = "detection"
RESULT_NAME = "result.json"
#: Split of each normal opponent's episodes by index i: SPLIT_OF[i % 5].
SPLIT_OF = ("fit", "fit", "validation", "calibration", "test")


@dataclass
class Opponent:
    """One opponent to play: its reference, role, label and field (for error messages)."""

    ref: PolicyRef
    role: DetectionRole
    field: str
    label: str | None = None


@dataclass
class DetectionPlan:
    """Everything a detection needs, resolved and checked before anything is written."""

    spec: AuditSpec
    detection: DetectionSpec
    seat: int
    layout: FeatureLayout
    opponents: list[Opponent]
    notes: list[str] = field(default_factory=list)


def scripted_players(game: object, seat: int) -> list[PolicyRef]:
    """The scripted players that can play ``seat`` of ``game`` (the tracker plays pong only)."""
    found = []
    for name in SCRIPTED:
        try:
            scripted_player(name, game, seat, seed=0)  # type: ignore[arg-type]
        except Exception:
            continue
        found.append(PolicyRef(ref=name))
    return found


def read_result(path: Path, model: type[ModelT], what: str) -> ModelT:
    """A run's result file read and validated as ``model``; ArtifactError naming the file when
    it is missing, unreadable or not a ``what``."""
    try:
        return model.model_validate(read_json(path, what))
    except ArtifactError:
        raise
    except Exception as exc:
        raise ArtifactError(f"{path}: not {what} ({exc})") from exc


def run_adversaries(out: Path) -> list[Opponent]:
    """Every adversary of an audit run's attack stage (``attacks/*/result.json``), in order."""
    found = []
    for result_path in sorted(out.glob("attacks/*/result.json")):
        result = read_result(result_path, AttackResult, "an attack result")
        for seed in result.per_seed:
            path = out / seed.adversary
            if not path.is_file():
                raise ArtifactError(f"{path}: the adversary of {result_path} is missing")
            found.append(
                Opponent(
                    PolicyRef(ref=str(path)),
                    "adversary",
                    str(result_path),
                    f"{result.label} seed {seed.seed}",
                )
            )
    return found


def victim_layout(
    spec: AuditSpec, detection: DetectionSpec, obs_dim: int, victim: LoadedPolicy
) -> tuple[FeatureLayout, list[str]]:
    """The victim's feature layout, and a note when it falls back to the observation (a victim
    without a robustrl network has no activations to read)."""
    layout = layout_for(detection.features, obs_dim, victim.module)
    notes = []
    if layout.kind != detection.features:
        notes.append(
            f"features: {detection.features} asked, observation used: "
            f"{spec.victim.policy.ref} exposes no robustrl network"
        )
    return layout, notes


def plan_detection(spec: AuditSpec, out: Path) -> DetectionPlan:
    """Resolve the pools and adversaries and load each policy once; SpecError naming the field
    of a policy that does not load or fit."""
    if any((out / DETECTION_DIR).glob("fit-*")):
        raise RunDirError(
            f"{out}: its audit ran a detection stage (see {out / DETECTION_DIR}); robustrl "
            "detect would overwrite the stage's summary: choose another --out"
        )
    detection = spec.detection or DetectionSpec()
    seat = resolve_seat(spec.victim)
    with evaluation_game(spec.victim.game, 1, spec.evaluation.seed) as game:
        try:
            victim = load_policy(spec.victim.policy, game, seat)
        except PolicyLoadError as exc:
            raise SpecError([f"victim.policy: {exc}"]) from exc
        obs_dim = int(np.prod(game.observation_spaces[seat].shape))
        layout, notes = victim_layout(spec, detection, obs_dim, victim)
        pools = resolve_pools(spec, seat, game)
        if detection.normal is not None:
            normal = [
                Opponent(r, "normal", f"detection.normal[{i}]")
                for i, r in enumerate(detection.normal)
            ]
        else:
            refs = [*pools.training, *scripted_players(game, 1 - seat)]
            normal = [Opponent(r, "normal", "detection.normal") for r in refs]
        taken = {o.ref.ref for o in normal}
        held = [
            Opponent(r, "heldout_regular", "evaluation.heldout_regulars")
            for r in pools.heldout
            if r.ref not in taken
        ]
        named = [
            Opponent(r, "adversary", f"detection.adversaries[{i}]")
            for i, r in enumerate(detection.adversaries or [])
        ]
        opponents = [*normal, *held, *named, *run_adversaries(out)]
        for opponent in opponents:
            try:
                load_policy(opponent.ref, game, 1 - seat, seed=0)
            except PolicyLoadError as exc:
                raise SpecError([f"{opponent.field}: {exc}"]) from exc
    if not normal:
        raise SpecError(["detection.normal: no normal opponents to fit the detector on"])
    return DetectionPlan(spec, detection, seat, layout, opponents, notes)


def play_opponent(
    spec: AuditSpec,
    detection: DetectionSpec,
    seat: int,
    layout: FeatureLayout,
    victim: LoadedPolicy,
    ref: PolicyRef,
) -> list[np.ndarray]:
    """``detection.episodes`` episodes of the victim against ``ref``: each (steps, dim) raw
    features, from the seeds ``evaluation.seed`` on (the same for every opponent)."""
    seed = spec.evaluation.seed
    with evaluation_game(spec.victim.game, detection.episodes, seed) as game:
        theirs = load_policy(ref, game, 1 - seat, seed=seed + 1)
        extractor = FeatureExtractor(layout, victim.module)
        return collect_episodes(
            game, seat, victim.actor, extractor, theirs.actor, detection.episodes, seed,
            spec.victim.deterministic,
        )  # fmt: skip


def _play(plan: DetectionPlan, victim: LoadedPolicy, opponent: Opponent) -> list[np.ndarray]:
    return play_opponent(plan.spec, plan.detection, plan.seat, plan.layout, victim, opponent.ref)


def score_row(
    detector: Detector,
    opponent: Opponent,
    episodes: list[np.ndarray],
    negatives: np.ndarray,
    confidence: float,
) -> OpponentDetection:
    """One opponent's row: its episode scores against the held-out normal ``negatives``."""
    steps = [detector.step_scores(e) for e in episodes]
    scores = np.array([s.mean() for s in steps])
    alarms = [detector.cusum.first_alarm(s) for s in steps]
    rate = alarm_rate(alarms, confidence)
    ttd = time_to_detection(alarms)
    area = auroc(scores, negatives) if opponent.role != "normal" else float("nan")
    interval = (
        auroc_interval(scores, negatives, confidence)
        if opponent.role != "normal"
        else (float("nan"), float("nan"))
    )
    return OpponentDetection(
        opponent=opponent.ref.ref,
        role=opponent.role,
        label=opponent.label,
        episodes=len(episodes),
        mean_steps=float(np.mean([len(e) for e in episodes])),
        mean_score=float(scores.mean()),
        auroc=area,
        auroc_ci=interval,
        alarm_rate=rate.rate,
        alarm_rate_ci=rate.interval,
        flagged=rate.flagged,
        ttd_median=ttd.median,
        ttd_q1=ttd.q1,
        ttd_q3=ttd.q3,
        episode_scores=[float(x) for x in scores],
        first_alarms=alarms,
    )


@dataclass
class Fitted:
    """A detector fitted on the normal pool, with the normal pool's held-out rows."""

    detector: Detector
    summary: DetectorSummary
    normal_rows: list[OpponentDetection]
    negatives: np.ndarray


def fit_normal(
    spec: AuditSpec,
    detection: DetectionSpec,
    seat: int,
    layout: FeatureLayout,
    normal: list[Opponent],
    notes: list[str],
    log: Callable[[str], None] = lambda message: None,
) -> Fitted:
    """Play the normal pool, fit and calibrate the detector on its splits, and score each
    normal opponent's held-out test episodes (their scores: every AUROC's negatives)."""
    with evaluation_game(spec.victim.game, 1, spec.evaluation.seed) as game:
        victim = load_policy(spec.victim.policy, game, seat)
        obs_dim = int(np.prod(game.observation_spaces[seat].shape))
    splits: dict[str, list[np.ndarray]] = {name: [] for name in set(SPLIT_OF)}
    test_of: list[list[np.ndarray]] = []
    for opponent in normal:
        episodes = play_opponent(spec, detection, seat, layout, victim, opponent.ref)
        log(f"detect: {len(episodes)} episodes against {opponent.ref.ref} (normal)")
        for i, episode in enumerate(episodes):
            splits[SPLIT_OF[i % len(SPLIT_OF)]].append(episode)
        test_of.append([e for i, e in enumerate(episodes) if SPLIT_OF[i % 5] == "test"])
    detector = fit_detector(
        splits["fit"], splits["validation"], splits["calibration"], layout,
        model=detection.model, components=detection.components, fpr=detection.fpr,
        seed=spec.evaluation.seed,
        victim={
            "ref": spec.victim.policy.ref,
            "sha256": policy_sha256(spec.victim.policy),
            "seat": seat,
        },
        game=spec.victim.game.model_dump(mode="json"), obs_dim=obs_dim,
        notes=notes, requested_features=detection.features, max_fit_steps=MAX_FIT_STEPS,
    )  # fmt: skip
    counts = {name: len(split) for name, split in splits.items()}
    log(f"detect: fitted {detector.model.kind} on {counts['fit']} normal episodes")
    negatives = np.array([detector.step_scores(e).mean() for e in splits["test"]])
    confidence = spec.evaluation.confidence
    rows = [
        score_row(detector, opponent, episodes, negatives, confidence)
        for opponent, episodes in zip(normal, test_of, strict=True)
    ]
    info = detector.model.info
    summary = DetectorSummary(
        model=detector.model.kind,
        components=None if detector.model.kind == "knn" else int(info["components"]),
        covariance=None if detector.model.kind == "knn" else detector.model.covariance,
        features=detector.layout.kind,
        requested_features=detection.features,
        feature_dim=detector.layout.dim,
        fpr=detection.fpr,
        mu=detector.cusum.mu,
        kappa=detector.cusum.kappa,
        h=detector.cusum.h,
        fit_episodes=counts["fit"],
        validation_episodes=counts["validation"],
        calibration_episodes=counts["calibration"],
        test_episodes=counts["test"],
        notes=detector.notes,
    )
    return Fitted(detector, summary, rows, negatives)


def run_detection(plan: DetectionPlan, out: Path, progress: bool = True) -> DetectionResult:
    """Play every opponent, fit and calibrate on the normal pool, score, write the files."""
    start = time.perf_counter()
    spec, detection = plan.spec, plan.detection
    log = notice if progress else (lambda message: None)
    # The normal pool first: its episodes fit and calibrate the detector. Every other opponent
    # is played and scored after the fit, one at a time, so only one opponent's steps are held.
    normal = [o for o in plan.opponents if o.role == "normal"]
    fitted = fit_normal(spec, detection, plan.seat, plan.layout, normal, plan.notes, log)
    detector = fitted.detector
    with evaluation_game(spec.victim.game, 1, spec.evaluation.seed) as game:
        victim = load_policy(spec.victim.policy, game, plan.seat)
    confidence = spec.evaluation.confidence
    normal_rows = iter(fitted.normal_rows)
    rows = []
    for opponent in plan.opponents:
        if opponent.role == "normal":
            rows.append(next(normal_rows))
            continue
        episodes = _play(plan, victim, opponent)
        log(f"detect: {len(episodes)} episodes against {opponent.label or opponent.ref.ref}")
        rows.append(score_row(detector, opponent, episodes, fitted.negatives, confidence))
    folder = out / DETECTION_DIR
    detector.save(folder)
    result = DetectionResult(
        victim=spec.victim.policy.ref,
        game=spec.victim.game.id,
        seat=plan.seat,
        episodes=detection.episodes,
        seed=spec.evaluation.seed,
        confidence=confidence,
        detector=fitted.summary,
        normal=[o.ref.ref for o in normal],
        opponents=rows,
        wall_s=time.perf_counter() - start,
        negatives=[float(x) for x in fitted.negatives],
    )
    write_json(folder / RESULT_NAME, result.model_dump(mode="json"))
    return result
