"""``robustrl detect``: fit a detector on the normal pool, calibrate it, score every opponent.

:func:`plan_detection` resolves and loads everything first (the victim, the normal pool, the
held-out regulars and the adversaries: ``detection.adversaries`` and, when the run directory is
an audit run, every adversary its attack stage trained), so bad input fails before anything is
written; :func:`run_detection` then plays, fits and writes ``DIR/detection/``:
``detector.safetensors``, ``detector.json`` and ``result.json``.

Each normal opponent plays ``detection.episodes`` fitting episodes from the seeds
``evaluation.seed`` on, split by index i: i mod 4 in {0, 1} fit the model, 2 chooses the
components (BIC) and gives the CUSUM's mu and kappa, 3 calibrates the threshold h. Every
opponent, normal ones included, then plays ``detection.episodes`` scored episodes from the seeds
``evaluation.seed + SCORE_SEED_OFFSET`` on: the same start states for everyone and none the
model was fitted on (a game's start state can weigh more in the features than the opponent:
scoring adversaries on the fitting seeds made them look as normal as the fit itself). The normal
opponents' scored episodes are the AUROC's negatives and their false alarm rates.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar, cast

import numpy as np
from pydantic import BaseModel

from robustrl.attacks.victim import resolve_seat
from robustrl.defenses.pools import resolve_pools
from robustrl.detection.collection import collect_episodes
from robustrl.detection.detector import Detector, fit_detector, policy_sha256
from robustrl.detection.features import FeatureExtractor, FeatureLayout, layout_for
from robustrl.detection.methods import method_layout, resolve_method, trace_features
from robustrl.detection.metrics import alarm_rate, auroc, auroc_interval, time_to_detection
from robustrl.detection.players import block_verdicts
from robustrl.detection.scores import Cusum
from robustrl.detection.traces import collect_traces
from robustrl.errors import ArtifactError, PolicyLoadError, RunDirError, SpecError
from robustrl.evaluation.matches import evaluation_game
from robustrl.games.base import Game
from robustrl.games.scripted import SCRIPTED, scripted_player
from robustrl.policies.io import LoadedPolicy, load_policy
from robustrl.results import (
    AttackResult,
    DetectionResult,
    DetectionRole,
    DetectorSummary,
    GamesVerdict,
    OpponentDetection,
)
from robustrl.specs import (
    MAX_DETECTION_EPISODES,
    AuditSpec,
    DetectionMethod,
    DetectionSpec,
    PolicyRef,
    recorded_policy,
)
from robustrl.storage import inside, notice, read_json, write_json

ModelT = TypeVar("ModelT", bound=BaseModel)

#: Most normal steps the density model is fitted on (a seeded subsample beyond).
MAX_FIT_STEPS = 20_000
#: Folder of the detection's files in the run directory.
DETECTION_DIR = "detection"
RESULT_NAME = "result.json"
#: Split of each normal opponent's fitting episodes by index i: SPLIT_OF[i % 4].
SPLIT_OF = ("fit", "fit", "validation", "calibration")
#: Scored episodes start from seeds this far from the fitting ones (no seed is shared: a
#: detection plays at most MAX_DETECTION_EPISODES episodes from consecutive seeds).
SCORE_SEED_OFFSET = MAX_DETECTION_EPISODES
#: Version of the fitting and scoring protocol (part of the audit stage's job keys).
PROTOCOL = 2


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
    it is missing, unreadable or not a valid ``what`` (a noun: "attack result")."""
    try:
        return model.model_validate(read_json(path, what))
    except ArtifactError:
        raise
    except Exception as exc:
        raise ArtifactError(f"{path}: not a valid {what} ({exc})") from exc


def run_adversaries(out: Path) -> list[Opponent]:
    """Every adversary of an audit run's attack stage (``attacks/*/result.json``), in order."""
    found = []
    for result_path in sorted(out.glob("attacks/*/result.json")):
        # The glob's paths start with ``out`` (relative where it is): inside() takes them
        # relative to the run.
        where = inside(out, result_path.relative_to(out))
        result = read_result(where, AttackResult, "attack result")
        for seed in result.per_seed:
            path = inside(out, seed.adversary)  # a path from a file: never outside the run
            if not path.is_file():
                raise ArtifactError(f"{path}: the adversary of {result_path} is missing")
            found.append(
                Opponent(
                    recorded_policy(path, result_path),
                    "adversary",
                    str(result_path),
                    f"{result.label} seed {seed.seed}",
                )
            )
    return found


def concrete_method(
    detection: DetectionSpec, game: Game, victim: LoadedPolicy
) -> tuple[DetectionSpec, list[str]]:
    """``detection`` with ``method: auto`` resolved for this game and victim
    (:func:`~robustrl.detection.methods.resolve_method`), and the note that says what it chose."""
    method, why = resolve_method(
        detection.method, game, victim.trainable, detection.reference is not None
    )
    if why is None:
        return detection, []
    return detection.model_copy(update={"method": method}), [why]


def victim_layout(
    spec: AuditSpec, detection: DetectionSpec, obs_dim: int, victim: LoadedPolicy
) -> tuple[FeatureLayout, list[str]]:
    """The victim's feature layout, and a note when it falls back to the observation (a victim
    without a robustrl network has no activations to read)."""
    if detection.method in ("value_surprise", "competence"):
        try:
            layout = method_layout(detection.method, detection.features, obs_dim, victim.trainable)
            return layout, []
        except ValueError as exc:
            raise SpecError([f"detection.method: {spec.victim.policy.ref}: {exc}"]) from None
    layout = layout_for(detection.features, obs_dim, victim.trainable)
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
        detection, chosen = concrete_method(detection, game, victim)
        layout, notes = victim_layout(spec, detection, obs_dim, victim)
        notes = [*chosen, *notes]
        model_dims(detection, obs_dim, layout)  # refuses dims beyond the features now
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
        extra = [
            Opponent(r, "normal", f"detection.{name}[{i}]")
            for name in ("background", "positives")
            for i, r in enumerate(getattr(detection, name) or [])
        ]
        if detection.method == "competence":
            reference = reference_ref(spec, detection)
            try:
                if load_policy(reference, game, 1 - seat).module is None:
                    raise PolicyLoadError(f"{reference.ref} is not a robustrl network")
            except PolicyLoadError as exc:
                raise SpecError([f"detection.reference: {exc}"]) from exc
        for opponent in [*opponents, *extra]:
            try:
                load_policy(opponent.ref, game, 1 - seat, seed=0)
            except PolicyLoadError as exc:
                raise SpecError([f"{opponent.field}: {exc}"]) from exc
    if not normal:
        raise SpecError(["detection.normal: no normal opponents to fit the detector on"])
    check_calibration(detection, len(normal))
    return DetectionPlan(spec, detection, seat, layout, opponents, notes)


def reference_ref(spec: AuditSpec, detection: DetectionSpec) -> PolicyRef:
    """The competence method's reference policy: ``detection.reference``, else the victim."""
    return detection.reference or spec.victim.policy


def play_opponent(
    spec: AuditSpec,
    detection: DetectionSpec,
    seat: int,
    layout: FeatureLayout,
    victim: LoadedPolicy,
    ref: PolicyRef,
    scored: bool = True,
) -> list[np.ndarray]:
    """``detection.episodes`` episodes of the victim against ``ref``: each (steps, dim) raw
    features, from the seeds ``evaluation.seed + SCORE_SEED_OFFSET`` on (``scored``: the same
    for every opponent) or, for fitting, ``evaluation.seed`` on."""
    seed = spec.evaluation.seed + (SCORE_SEED_OFFSET if scored else 0)
    with evaluation_game(spec.victim.game, detection.episodes, seed) as game:
        theirs = load_policy(ref, game, 1 - seat, seed=seed + 1)
        if layout.kind == "competence":  # the opponent's play, scored by the reference
            reference = load_policy(reference_ref(spec, detection), game, 1 - seat)
            traces = collect_traces(
                game, seat, victim.actor, theirs.actor, detection.episodes, seed,
                spec.victim.deterministic,
            )  # fmt: skip
            return trace_features(traces, layout, victim.trainable, reference.module)
        extractor = FeatureExtractor(layout, victim.trainable)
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
        games=games_verdicts(detector, scores, confidence),
    )


def games_verdicts(
    detector: Detector, scores: np.ndarray, confidence: float
) -> list[GamesVerdict] | None:
    """An opponent's verdicts after k games (its episode ``scores`` in the order played), for
    each k the detector records a threshold for; None for a detector without them."""
    if not detector.game_thresholds:
        return None
    out = []
    for games, threshold in sorted(detector.game_thresholds.items()):
        verdicts = block_verdicts(scores, games, threshold)
        rate = alarm_rate([1 if v else None for v in verdicts], confidence)
        out.append(
            GamesVerdict(
                games=games,
                blocks=rate.episodes,
                flagged=rate.flagged,
                rate=rate.rate,
                rate_ci=rate.interval,
            )
        )
    return out


def with_heldout_auroc(rows: list[OpponentDetection], confidence: float) -> list[OpponentDetection]:
    """``rows`` with each adversary's AUROC against the pooled episodes of the held-out regular
    agents (opponents the detector never saw) filled in; unchanged without held-out regulars."""
    held = [s for r in rows if r.role == "heldout_regular" for s in r.episode_scores or []]
    if not held:
        return rows
    negatives = np.array(held)
    out = []
    for row in rows:
        if row.role == "adversary" and row.episode_scores:
            scores = np.array(row.episode_scores)
            row = row.model_copy(
                update={
                    "auroc_heldout": auroc(scores, negatives),
                    "auroc_heldout_ci": auroc_interval(scores, negatives, confidence),
                }
            )
        out.append(row)
    return out


def opponent_threshold(
    detector: Detector,
    groups: list[dict[str, list[np.ndarray]]],
    fit_on: Callable[[list[dict[str, list[np.ndarray]]], list[str]], Detector],
    fpr: float,
) -> Cusum:
    """The detector's CUSUM with the threshold for opponents the fit never saw: each normal
    opponent in turn is left out, a detector is refitted on the others, and every fitting
    episode of the left-out opponent is scored by it. Each refit's CUSUM peaks are measured in
    units of its own kappa (half its per-step score's standard deviation), so peaks of
    different refits compare; h is the (1 - fpr) quantile of them all, in units of the full
    detector's kappa."""
    peaks = []
    for j, left_out in enumerate(groups):
        refit = fit_on(groups[:j] + groups[j + 1 :], [])
        unit = refit.cusum.kappa if refit.cusum.kappa > 0 else 1.0
        for episodes in left_out.values():
            peaks += [refit.cusum.peak(refit.step_scores(e)) / unit for e in episodes]
    unit = detector.cusum.kappa if detector.cusum.kappa > 0 else 1.0
    h = float(np.quantile(peaks, 1.0 - fpr, method="higher")) * unit
    return Cusum(detector.cusum.mu, detector.cusum.kappa, h)


def check_calibration(detection: DetectionSpec, normal: int) -> None:
    """SpecError when leave-one-opponent-out calibration has fewer than 2 normal opponents."""
    if detection.calibration == "opponents" and normal < 2:
        raise SpecError(
            [
                "detection.calibration: 'opponents' leaves one normal opponent out at a time "
                f"and needs at least 2; the normal pool has {normal}"
            ]
        )


def model_dims(detection: DetectionSpec, obs_dim: int, layout: FeatureLayout) -> int | None:
    """The principal components the density model reads (None: all features unprojected);
    SpecError when ``detection.dims`` asks for more than the features have."""
    if detection.dims == "all":
        return None
    if detection.dims == "observation":
        return min(obs_dim, layout.dim)
    if detection.dims > layout.dim:
        raise SpecError(
            [
                f"detection.dims: {detection.dims} components asked, but the features "
                f"({layout.kind}) have {layout.dim}"
            ]
        )
    return detection.dims


@dataclass
class Fitted:
    """A detector fitted on the normal pool, with the normal pool's scored rows."""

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
    """Play the normal pool, fit and calibrate the detector on its fitting episodes' splits,
    and score each normal opponent's scored episodes (their scores: every AUROC's negatives)."""
    with evaluation_game(spec.victim.game, 1, spec.evaluation.seed) as game:
        victim = load_policy(spec.victim.policy, game, seat)
        obs_dim = int(np.prod(game.observation_spaces[seat].shape))
    groups: list[dict[str, list[np.ndarray]]] = []  # per normal opponent: split -> episodes
    test_of: list[list[np.ndarray]] = []  # per normal opponent: its scored episodes
    for opponent in normal:
        episodes = play_opponent(spec, detection, seat, layout, victim, opponent.ref, False)
        log(f"detect: {len(episodes)} episodes against {opponent.ref.ref} (normal)")
        group: dict[str, list[np.ndarray]] = {name: [] for name in SPLIT_OF}
        for i, episode in enumerate(episodes):
            group[SPLIT_OF[i % len(SPLIT_OF)]].append(episode)
        groups.append(group)
        test_of.append(play_opponent(spec, detection, seat, layout, victim, opponent.ref))

    extra: dict[str, list[np.ndarray]] = {"background": [], "positives": []}
    for name in extra:
        for ref in getattr(detection, name) or []:
            extra[name] += play_opponent(spec, detection, seat, layout, victim, ref, False)
            log(f"detect: {detection.episodes} episodes against {ref.ref} ({name})")
    reference = None
    if detection.method == "competence":
        chosen = reference_ref(spec, detection)
        reference = {"ref": chosen.ref, "sha256": policy_sha256(chosen), "seat": 1 - seat}
    facts = {
        name: [r.ref for r in getattr(detection, name)]
        for name in extra
        if getattr(detection, name) is not None
    }

    def fit_on(members: list[dict[str, list[np.ndarray]]], notes: list[str]) -> Detector:
        split = {name: [e for g in members for e in g[name]] for name in SPLIT_OF}
        # The background of the likelihood ratio: its own players and the normal pool's.
        background = [*extra["background"], *split["fit"]] if extra["background"] else []
        return fit_detector(
            split["fit"], split["validation"], split["calibration"], layout,
            model=detection.model, components=detection.components, fpr=detection.fpr,
            seed=spec.evaluation.seed,
            victim={
                "ref": spec.victim.policy.ref,
                "sha256": policy_sha256(spec.victim.policy),
                "seat": seat,
            },
            game=spec.victim.game.model_dump(mode="json"), obs_dim=obs_dim,
            notes=notes, requested_features=detection.features, max_fit_steps=MAX_FIT_STEPS,
            dims=model_dims(detection, obs_dim, layout),
            # plan_detection and the audit's setup resolved method auto (concrete_method)
            method=cast(DetectionMethod, detection.method),
            background=background, positives=extra["positives"],
            reference=reference, method_facts=facts,
            calibration_players=[i for i, g in enumerate(members) for _ in g["calibration"]],
        )  # fmt: skip

    detector = fit_on(groups, notes)
    counts = {name: sum(len(g[name]) for g in groups) for name in SPLIT_OF}
    log(f"detect: fitted {detector.model.kind} on {counts['fit']} normal episodes")
    if detection.calibration == "opponents":
        detector.cusum = opponent_threshold(detector, groups, fit_on, detection.fpr)
        detector.calibration = "opponents"
        detector.notes.append(
            f"threshold h from {len(groups)} normal opponents, each left out of a refit in turn "
            "(its episodes scored by a detector that never saw it)"
        )
        log(f"detect: threshold calibrated on {len(groups)} left-out normal opponents")
    negatives = np.array([detector.step_scores(e).mean() for tests in test_of for e in tests])
    confidence = spec.evaluation.confidence
    rows = [
        score_row(detector, opponent, episodes, negatives, confidence)
        for opponent, episodes in zip(normal, test_of, strict=True)
    ]
    info = detector.model.info
    mixture = detector.model.kind in ("gmm", "gaussian")
    summary = DetectorSummary(
        method=detector.method,
        model=detector.model.kind,
        components=int(info["components"]) if mixture else None,
        covariance=detector.model.covariance if mixture else None,
        features=detector.layout.kind,
        requested_features=detection.features,
        feature_dim=detector.layout.dim,
        dims=None if detector.projection is None else detector.projection.dims,
        calibration=detector.calibration,
        fpr=detection.fpr,
        mu=detector.cusum.mu,
        kappa=detector.cusum.kappa,
        h=detector.cusum.h,
        fit_episodes=counts["fit"],
        validation_episodes=counts["validation"],
        calibration_episodes=counts["calibration"],
        test_episodes=sum(len(tests) for tests in test_of),
        notes=detector.notes,
        game_thresholds={str(k): v for k, v in detector.game_thresholds.items()} or None,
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
        opponents=with_heldout_auroc(rows, confidence),
        wall_s=time.perf_counter() - start,
        negatives=[float(x) for x in fitted.negatives],
    )
    write_json(folder / RESULT_NAME, result.model_dump(mode="json"))
    return result
