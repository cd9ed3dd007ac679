"""Stage ``attacks``: every attack x seed against the victim, as one batch of parallel jobs.

Each seed trains in its own content-keyed folder ``attacks/LABEL/seed-S-KEY``
(:func:`seed_job`); the attack's summary across seeds is ``attacks/LABEL/result.json``, which
carries, for every attack but the baseline, its paired comparison with the run's baseline attack
(``versus_baseline``, :func:`robustrl.evaluation.paired.attach_comparisons`). The defense's
re-attacks are the same jobs, nested in the defense's folders.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from robustrl.attacks.training import summarize, train_adversary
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
from robustrl.detection.stealth import monitor_identity, stealth_extensions
from robustrl.evaluation.paired import attach_comparisons
from robustrl.results import AttackResult, SeedResult, strongest
from robustrl.specs import AttackSpecBase, AuditSpec, EvalSpec, VictimSpec


def job_key(victim: VictimSpec, attack: AttackSpecBase, evaluation: EvalSpec, seed: int) -> str:
    """Content hash of everything a seed's result depends on (the victim by its files)."""
    inputs: dict[str, Any] = {
        "victim": victim_identity(victim),
        "attack": attack.digest(),
        # The held-out regular agents measure a defense's generalization, never an attack
        # seed: left out, a spec that gains them (or changes them) reuses its finished attacks,
        # and a spec without them keeps the key it always had.
        "evaluation": evaluation.model_copy(update={"heldout_regulars": None}).digest(),
        "seed": seed,
    }
    # Policies an attack trains against besides the victim (the curriculum's snapshots), by
    # their bytes: a snapshot replaced at the same path trains a new job.
    snapshots = getattr(attack, "snapshots", None)
    if snapshots:
        inputs["snapshots"] = [policy_identity(ref) for ref in snapshots]
    # The stealth penalty's monitor, by its bytes (a refitted detector trains a new job).
    if attack.detection_penalty is not None:
        inputs["monitor"] = monitor_identity(attack.detection_penalty)
    return content_key(inputs)


def seed_job(
    root: Path, parent: str, victim: VictimSpec, attack: AttackSpecBase, evaluation: EvalSpec,
    seed: int, what: str | None = None,
) -> JobFolder:  # fmt: skip
    """``parent/seed-S-KEY``: a changed victim, attack or evaluation trains into a new folder."""
    key = job_key(victim, attack, evaluation, seed)
    return JobFolder(
        root, f"{parent}/seed-{seed}-{key[:10]}", key, what or f"attack {attack.label} seed {seed}"
    )


def adversary_job(
    victim: VictimSpec,
    attack: AttackSpecBase,
    evaluation: EvalSpec,
    seed: int,
    folder: JobFolder,
    progress: bool = True,
    label: str | None = None,
) -> dict[str, Any]:
    """One attack seed in its folder: reused when finished and verified, else trained (from its
    checkpoint). The adversary's path in the result is relative to the run directory. ``label``
    names its progress lines (a defense's re-attack)."""

    def compute() -> dict[str, Any]:
        extra = stealth_extensions(attack, victim)
        trained = train_adversary(
            victim, attack, evaluation, seed, folder.path, progress, extra, label=label
        )
        trained.adversary = folder.relative(trained.adversary)
        return trained.model_dump(mode="json")

    return run_job(folder, compute)


def attack_jobs(ctx: RunContext, attack: AttackSpecBase) -> list[Job]:
    """One job per seed of ``attack``, each training into its own content-keyed folder."""
    spec = ctx.spec
    jobs = []
    for seed in range(attack.seed, attack.seed + attack.seeds):
        folder = seed_job(
            ctx.out, f"attacks/{attack.label}", spec.victim, attack, spec.evaluation, seed
        )
        kwargs = {
            "victim": spec.victim,
            "attack": attack,
            "evaluation": spec.evaluation,
            "seed": seed,
            "folder": folder,
            "progress": ctx.progress,
        }
        jobs.append(Job(folder.what, adversary_job, kwargs, folder=folder, model=SeedResult))
    return jobs


def run_attacks(
    ctx: RunContext, attacks: Sequence[AttackSpecBase] | None = None
) -> list[AttackResult]:
    """The stage: all seeds of all ``attacks`` (default: the spec's), then their summaries."""
    spec = ctx.spec
    chosen = list(spec.attacks) if attacks is None else list(attacks)
    per_attack = [attack_jobs(ctx, attack) for attack in chosen]
    # Seed by seed across the attacks (baseline seed 0, guided seed 0, baseline seed 1, ...):
    # a long run stopped midway then holds whole paired seeds, not one attack's seeds only.
    jobs: list[Job] = []
    owners: list[int] = []
    for k in range(max((len(made) for made in per_attack), default=0)):
        for i, made in enumerate(per_attack):
            if k < len(made):
                jobs.append(made[k])
                owners.append(i)
    totals = [job.kwargs["attack"].timesteps for job in jobs]
    results = [SeedResult.model_validate(r) for r in ctx.run_stage("attacks", jobs, totals)]
    summaries = []
    for i, attack in enumerate(chosen):
        seeds = [r for r, owner in zip(results, owners, strict=True) if owner == i]
        summaries.append(summarize(attack, seeds, spec.evaluation))
    # Every summary exists: each attack is compared with the run's baseline, seed by seed.
    evaluation = spec.evaluation
    summaries = attach_comparisons(summaries, evaluation.confidence, evaluation.bootstrap_samples)
    for attack, summary in zip(chosen, summaries, strict=True):
        ctx.write_summary(f"attacks/{attack.label}/{RESULT}", summary.model_dump(mode="json"))
    return summaries


def defended_attack(
    spec: AuditSpec, results: list[AttackResult]
) -> tuple[AttackSpecBase, AttackResult]:
    """The attack the defense hardens against and re-attacks with: ``defense.attack`` if named,
    else the strongest of ``results``."""
    named = spec.defense.attack if spec.defense is not None else None
    result = next((r for r in results if r.label == named), None) or strongest(results)
    return next(a for a in spec.attacks if a.label == result.label), result
