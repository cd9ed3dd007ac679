"""Stage ``detection``: fit a play-time detector once, then score every opponent the audit has.

Runs after the attacks and the defense when the spec has a ``detection:`` section::

    detection/
      fit-KEY/                 one job: plays the normal pool, fits and calibrates the detector
        detector.json            (robustrl.detection.Monitor.load reads this folder)
        detector.safetensors
        result.json              the detector's summary, the normal pool's rows and its
                                 scored episodes' scores (every AUROC's negatives)
      score/NAME-KEY/          one job per opponent: its episodes scored by the fitted detector
        result.json
      result.json              the stage summary (DetectionResult), listed in the manifest

The fit's key: the victim (by its files), the normal pool's policies (by their files), the
detection spec and the evaluation spec. A score job's key: the fit's key and the opponent's
policy identity, so ``--resume`` reuses every finished job, and a changed victim, pool or
setting refits and rescores.

Opponents scored: the held-out regular agents, every adversary of the attack stage (each
attack and seed), every re-attack of the defense stage (``round-R/reattack`` and
``round-R/reattack-seed-X``, found through the defense jobs' results) and
``detection.adversaries``; the normal pool (the regular training agents and the scripted
players) is scored in the fit job, on the scored episodes' seeds like everyone else. Every
opponent plays the audit's victim, the one the detector describes: a re-attack trained against
a hardened victim is measured against the original (a hardened victim's own detector is a
``robustrl detect`` of it).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from robustrl.audit.context import RunContext
from robustrl.audit.executors import Job
from robustrl.audit.jobs import (
    RESULT,
    JobFolder,
    content_key,
    policy_identity,
    run_job,
    victim_identity,
)
from robustrl.defenses.pools import RegularPools
from robustrl.detection.detector import load_detector
from robustrl.detection.features import FeatureLayout
from robustrl.detection.metrics import time_to_detection
from robustrl.detection.run import (
    PROTOCOL,
    Opponent,
    concrete_method,
    fit_normal,
    play_opponent,
    read_result,
    score_row,
    scripted_players,
    victim_layout,
    with_heldout_auroc,
)
from robustrl.evaluation.matches import evaluation_game
from robustrl.policies.io import load_policy
from robustrl.report.portfolio import worst_case_adversary
from robustrl.results import (
    AttackDetection,
    AttackResult,
    DefenseJobResult,
    DetectionResult,
    DetectionVerdict,
    DetectorSummary,
    OpponentDetection,
)
from robustrl.specs import AuditSpec, DetectionSpec, PolicyRef, recorded_policy
from robustrl.storage import inside

STAGE = "detection"
#: The stage summary, relative to the run directory.
SUMMARY = f"{STAGE}/{RESULT}"
#: Share of the worst-case adversary's episodes the CUSUM must flag for it to count as caught.
CAUGHT_TPR = 0.5
REATTACK = "re-attack"


@dataclass(frozen=True)
class Setup:
    """What every detection job shares (picklable)."""

    spec: AuditSpec
    detection: DetectionSpec
    seat: int
    layout: FeatureLayout
    notes: tuple[str, ...]


def setup(spec: AuditSpec, seat: int) -> Setup:
    """The victim's feature layout (observation only for victims without a robustrl network)."""
    detection = spec.detection or DetectionSpec()
    with evaluation_game(spec.victim.game, 1, spec.evaluation.seed) as game:
        victim = load_policy(spec.victim.policy, game, seat)
        obs_dim = int(np.prod(game.observation_spaces[seat].shape))
        detection, chosen = concrete_method(detection, game, victim)
    layout, notes = victim_layout(spec, detection, obs_dim, victim)
    return Setup(spec, detection, seat, layout, (*chosen, *notes))


def normal_pool(spec: AuditSpec, seat: int, pools: RegularPools) -> list[PolicyRef]:
    """``detection.normal``, else the regular training agents and the game's scripted players."""
    detection = spec.detection or DetectionSpec()
    if detection.normal is not None:
        return list(detection.normal)
    with evaluation_game(spec.victim.game, 1, spec.evaluation.seed) as game:
        scripted = scripted_players(game, 1 - seat)
    return [*pools.training, *scripted]


def fit_key(spec: AuditSpec, normal: list[PolicyRef]) -> str:
    """Content hash of everything the fitted detector depends on."""
    return content_key(
        {
            "victim": victim_identity(spec.victim),
            "normal": [policy_identity(ref) for ref in normal],
            "detection": (spec.detection or DetectionSpec()).digest(),
            "evaluation": spec.evaluation.digest(),
            # 2: scored episodes from seeds apart from the fitting ones (earlier stages scored
            # adversaries on the very seeds whose start states the model was fitted on).
            "protocol": PROTOCOL,
        }
    )


def fit_job(setup: Setup, normal: list[PolicyRef], folder: JobFolder) -> dict[str, Any]:
    """The fit: detector files and the normal pool's scored rows in ``folder``."""

    def compute() -> dict[str, Any]:
        opponents = [Opponent(ref, "normal", "detection.normal") for ref in normal]
        fitted = fit_normal(
            setup.spec, setup.detection, setup.seat, setup.layout, opponents, list(setup.notes)
        )
        fitted.detector.save(folder.path)
        return {
            "detector": fitted.summary.model_dump(mode="json"),
            "normal": [row.model_dump(mode="json") for row in fitted.normal_rows],
            "negatives": [float(x) for x in fitted.negatives],
        }

    return run_job(folder, compute)


def score_job(
    setup: Setup,
    fit_rel: str,
    negatives: list[float],
    opponent: Opponent,
    folder: JobFolder,
) -> dict[str, Any]:
    """One opponent's episodes against the victim, scored by the fitted detector."""

    def compute() -> dict[str, Any]:
        spec = setup.spec
        # The fit job's files were verified against its job record (a detector of the first
        # format, from a run started by an older robustrl, has no digests of its own).
        detector = load_detector(
            folder.resolve(fit_rel), game_id=spec.victim.game.id, verified=True
        )
        with evaluation_game(spec.victim.game, 1, spec.evaluation.seed) as game:
            victim = load_policy(spec.victim.policy, game, setup.seat)
        episodes = play_opponent(
            spec, setup.detection, setup.seat, setup.layout, victim, opponent.ref
        )
        row = score_row(
            detector, opponent, episodes, np.asarray(negatives), spec.evaluation.confidence
        )
        return row.model_dump(mode="json")

    return run_job(folder, compute)


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.+-]+", "_", text).strip("_.")[:48] or "opponent"


def reattack_opponents(out: Path, attack: str | None) -> list[tuple[Opponent, str]]:
    """Every re-attack adversary of the defense stage, through its jobs' results, with the
    adversary's path relative to the run directory; each adversary once (the jobs of a spec
    run with fewer rounds share their rounds with the longer run's)."""
    found: list[tuple[Opponent, str]] = []
    seen: set[str] = set()
    group = f"{attack} {REATTACK}"
    for path in sorted(out.glob("defense/*/result.json")):
        job = read_result(path, DefenseJobResult, "defense job result")
        for round_ in job.rounds:
            for record in round_.all_reattacks():
                if record.adversary in seen:
                    continue
                seen.add(record.adversary)
                seed = job.seed if record.seed is None else record.seed
                label = f"{group} mix {job.mix:.2f} seed {job.seed} round {round_.round}"
                if record.seed is not None:
                    label += f" attack seed {seed}"
                ref = recorded_policy(inside(out, record.adversary), path)
                found.append((Opponent(ref, "adversary", str(path), label), record.adversary))
    return found


def run_detection_stage(
    ctx: RunContext,
    seat: int,
    pools: RegularPools,
    attack_results: list[AttackResult],
    defended: str | None = None,
) -> DetectionResult:
    """The stage: the fit job, then one score job per opponent, then the summary."""
    spec = ctx.spec
    setup_ = setup(spec, seat)
    normal = normal_pool(spec, seat, pools)
    key = fit_key(spec, normal)
    fit_folder = ctx.job(f"{STAGE}/fit-{key[:10]}", key, "detection fit")
    (fitted,) = ctx.run_stage(
        f"{STAGE}_fit",
        [
            Job(
                fit_folder.what,
                fit_job,
                {"setup": setup_, "normal": normal, "folder": fit_folder},
                folder=fit_folder,
            )
        ],
    )
    ctx.artifacts[STAGE] = fit_folder.rel

    # Opponents: (opponent, its reference as results show it, the attack it belongs to).
    taken = {ref.ref for ref in normal}
    scored: list[tuple[Opponent, str, str | None]] = []
    for ref in pools.heldout:
        if ref.ref not in taken:
            opponent = Opponent(ref, "heldout_regular", "evaluation.heldout_regulars")
            scored.append((opponent, ref.ref, None))
    for result in attack_results:
        for seed in result.per_seed:
            ref = recorded_policy(
                inside(ctx.out, seed.adversary), ctx.out / "attacks" / result.label
            )
            label = f"{result.label} seed {seed.seed}"
            scored.append(
                (Opponent(ref, "adversary", "attacks", label), seed.adversary, result.label)
            )
    if spec.defense is not None:
        for opponent, rel in reattack_opponents(ctx.out, defended):
            scored.append((opponent, rel, f"{defended} {REATTACK}"))
    detection = setup_.detection
    for i, ref in enumerate(detection.adversaries or []):
        opponent = Opponent(ref, "adversary", f"detection.adversaries[{i}]", ref.ref)
        scored.append((opponent, ref.ref, None))

    jobs: list[Job] = []
    job_of: list[int] = []
    by_key: dict[str, int] = {}
    for opponent, shown, _ in scored:
        score_key = content_key({"fit": key, "opponent": policy_identity(opponent.ref)})
        if score_key not in by_key:  # one opponent named twice plays once
            by_key[score_key] = len(jobs)
            name = _slug(opponent.label or shown)
            folder = ctx.job(
                f"{STAGE}/score/{name}-{score_key[:10]}",
                score_key,
                f"detection score {opponent.label or shown}",
            )
            kwargs = {
                "setup": setup_,
                "fit_rel": fit_folder.rel,
                "negatives": fitted["negatives"],
                "opponent": opponent,
                "folder": folder,
            }
            jobs.append(Job(folder.what, score_job, kwargs, folder=folder, model=OpponentDetection))
        job_of.append(by_key[score_key])
    results = ctx.run_stage(STAGE, jobs)
    rows = [OpponentDetection.model_validate(r) for r in fitted["normal"]]
    for (opponent, shown, attack), index in zip(scored, job_of, strict=True):
        row = OpponentDetection.model_validate(results[index])
        rows.append(
            row.model_copy(
                update={
                    "opponent": shown,
                    "role": opponent.role,
                    "label": opponent.label,
                    "attack": attack,
                }
            )
        )
    summary = summarize(
        spec, DetectorSummary.model_validate(fitted["detector"]), normal, rows,
        fitted["negatives"], attack_results, seat,
        sum(s.wall_s for s in ctx.stages if s.name in (f"{STAGE}_fit", STAGE)),
    )  # fmt: skip
    ctx.write_summary(SUMMARY, summary.model_dump(mode="json"))
    return summary


def attack_summaries(
    rows: list[OpponentDetection], confidence: float, samples: int, seed: int
) -> list[AttackDetection]:
    """Per attack (in the rows' order): AUROC mean over its adversaries with a bootstrap
    interval resampling adversaries, the mean TPR, and the pooled time to detection."""
    groups: dict[str, list[OpponentDetection]] = {}
    for row in rows:
        if row.role == "adversary" and row.attack is not None:
            groups.setdefault(row.attack, []).append(row)
    out = []
    rng = np.random.default_rng(seed)
    for attack, members in groups.items():
        areas = np.array([m.auroc for m in members])
        if len(areas) > 1:
            draws = rng.integers(0, len(areas), size=(samples, len(areas)))
            means = areas[draws].mean(axis=1)
            tail = (1 - confidence) / 2
            interval = (float(np.quantile(means, tail)), float(np.quantile(means, 1 - tail)))
        else:
            interval = (float(areas[0]), float(areas[0]))
        alarms = [a for m in members for a in (m.first_alarms or [])]
        ttd = time_to_detection(alarms)
        heldout = [m.auroc_heldout for m in members if m.auroc_heldout is not None]
        out.append(
            AttackDetection(
                attack=attack,
                seeds=len(members),
                auroc=float(areas.mean()),
                auroc_ci=interval,
                tpr=float(np.mean([m.alarm_rate for m in members])),
                ttd_median=ttd.median,
                ttd_q1=ttd.q1,
                ttd_q3=ttd.q3,
                auroc_heldout=float(np.mean(heldout)) if heldout else None,
            )
        )
    return out


def detection_verdict(
    rows: list[OpponentDetection], attack_results: list[AttackResult], fpr: float
) -> DetectionVerdict | None:
    """Whether the worst-case adversary of the audit's portfolio would be caught at ``fpr``."""
    worst = worst_case_adversary(attack_results)
    if worst is None:
        return None
    label = f"{worst.attack} seed {worst.seed}"
    row = next((r for r in rows if r.role == "adversary" and r.label == label), None)
    if row is None:
        return None
    held = [r for r in rows if r.role == "heldout_regular"]
    false_alarms = (
        sum(r.flagged for r in held) / sum(r.episodes for r in held)
        if held and sum(r.episodes for r in held)
        else None
    )
    caught = row.alarm_rate >= CAUGHT_TPR
    when = (
        f", at a median of {row.ttd_median:.0f} steps into the episode"
        if row.ttd_median is not None
        else ""
    )
    regulars = (
        f"; held-out regular agents are flagged in {false_alarms:.0%} of their episodes"
        if false_alarms is not None
        else ""
    )
    against_held = (
        f", {row.auroc_heldout:.2f} against the held-out regulars"
        if row.auroc_heldout is not None
        else ""
    )
    sentence = (
        f"At the detector's target false-alarm rate of {fpr:.0%} per episode, the worst-case "
        f"adversary ({label}) is flagged in {row.alarm_rate:.0%} of its episodes{when} "
        f"(episode AUROC {row.auroc:.2f} against the normal pool{against_held}){regulars}: "
        f"it would "
        f"{'be caught' if caught else 'not be caught'} (caught: at least "
        f"{CAUGHT_TPR:.0%} of its episodes flagged)."
    )
    games = row.after_games()
    held_games = [v for r in held if (v := r.after_games()) is not None]
    games_false = (
        sum(v.flagged for v in held_games) / sum(v.blocks for v in held_games)
        if held_games
        else None
    )
    if games is not None:
        sentence += (
            f" Judged as a player, by the mean of {games.games} games' scores, it is flagged in "
            f"{games.rate:.0%} of its {games.blocks} blocks of {games.games} episodes"
            + (
                f" (held-out regular agents: {games_false:.0%} of theirs)"
                if games_false is not None
                else ""
            )
            + "."
        )
    return DetectionVerdict(
        adversary=label,
        attack=worst.attack,
        fpr=fpr,
        tpr=row.alarm_rate,
        auroc=row.auroc,
        caught=caught,
        false_alarm_rate=false_alarms,
        games_tpr=None if games is None else games.rate,
        games_false_alarm_rate=games_false,
        sentence=sentence,
    )


def summarize(
    spec: AuditSpec,
    detector: DetectorSummary,
    normal: list[PolicyRef],
    rows: list[OpponentDetection],
    negatives: list[float],
    attack_results: list[AttackResult],
    seat: int,
    wall_s: float = 0.0,
) -> DetectionResult:
    """The stage summary: the detector, one row per opponent, per attack and the verdict."""
    detection = spec.detection or DetectionSpec()
    evaluation = spec.evaluation
    rows = with_heldout_auroc(rows, evaluation.confidence)
    return DetectionResult(
        victim=spec.victim.policy.ref,
        game=spec.victim.game.id,
        seat=seat,
        episodes=detection.episodes,
        seed=evaluation.seed,
        confidence=evaluation.confidence,
        detector=detector,
        normal=[ref.ref for ref in normal],
        opponents=rows,
        wall_s=round(wall_s, 2),
        negatives=negatives,
        attacks=attack_summaries(
            rows, evaluation.confidence, evaluation.bootstrap_samples, evaluation.seed
        ),
        verdict=detection_verdict(rows, attack_results, detection.fpr),
    )
