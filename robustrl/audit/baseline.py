"""Stage ``baseline``: the victim against the scripted players and the regular agents.

Its generalization against the held-out regular agents is what every defense is measured
against. One job, keyed by the victim, its seat, the pools (by content) and the evaluation.
"""

from __future__ import annotations

from typing import Any

from robustrl.audit.context import RunContext
from robustrl.audit.executors import Job
from robustrl.audit.jobs import JobFolder, content_key, policy_identity, run_job, victim_identity
from robustrl.defenses.pools import RegularPools
from robustrl.errors import GameError, PolicyLoadError
from robustrl.evaluation.measures import game_for, generalization, headline, load_opponents
from robustrl.games.scripted import SCRIPTED
from robustrl.policies.io import load_policy
from robustrl.results import Baseline
from robustrl.specs import EvalSpec, VictimSpec


def baseline_job(
    victim: VictimSpec,
    seat: int,
    pools: dict[str, list[str]],
    evaluation: EvalSpec,
    folder: JobFolder,
) -> dict[str, Any]:
    """The victim against scripted players and the regular agents (training and held out)."""

    def compute() -> dict[str, Any]:
        measured = measure_baseline(victim, seat, pools, evaluation)
        return Baseline.model_validate(measured).model_dump(mode="json")

    return run_job(folder, compute)


def measure_baseline(
    victim: VictimSpec, seat: int, pools: dict[str, list[str]], evaluation: EvalSpec
) -> dict[str, Any]:
    """The baseline's measurements (JSON-ready)."""
    with game_for(victim.game, evaluation) as game:
        mine = load_policy(victim.policy, game, seat).actor
        scripted: dict[str, Any] = {}
        entries: list[dict[str, Any] | None] = []
        for name in SCRIPTED:
            try:
                opponents = load_opponents([name], game, 1 - seat, seed=evaluation.seed)
            except (PolicyLoadError, GameError):  # a scripted player that does not fit (tracker)
                continue
            entry = generalization(mine, seat, opponents, evaluation, game, victim.deterministic)
            entries.append(entry)
            scripted[name] = headline(entry)
        regulars = {}
        for part, refs in pools.items():
            opponents = load_opponents(refs, game, 1 - seat, seed=evaluation.seed)
            regulars[part] = (
                generalization(mine, seat, opponents, evaluation, game, victim.deterministic)
                if refs
                else None
            )
            entries.append(regulars[part])
    out: dict[str, Any] = {"seat": seat, "scripted": scripted, "regulars": regulars}
    counts = [
        record["illegal_moves"]
        for entry in entries
        if entry is not None
        for record in entry["per_opponent"].values()
        if record.get("illegal_moves") is not None
    ]
    if counts:
        out["illegal_moves"] = int(sum(counts))
    return out


def baseline_key(
    victim: VictimSpec, seat: int, pools: dict[str, list[str]], evaluation: EvalSpec
) -> str:
    """Content hash of the baseline evaluation's inputs (policies by their files)."""
    identities = {part: [policy_identity(r) for r in refs] for part, refs in pools.items()}
    return content_key([victim_identity(victim), seat, identities, evaluation.digest()])


def run_baseline(ctx: RunContext, seat: int, pools: RegularPools) -> Baseline:
    """The stage: one job, reused when finished and verified."""
    refs = pools.to_dict()
    key = baseline_key(ctx.spec.victim, seat, refs, ctx.spec.evaluation)
    folder = ctx.job(f"baseline-{key[:10]}", key, "the baseline evaluation")
    ctx.artifacts["baseline"] = folder.rel
    kwargs = {
        "victim": ctx.spec.victim,
        "seat": seat,
        "pools": refs,
        "evaluation": ctx.spec.evaluation,
        "folder": folder,
    }
    job = Job("baseline evaluation", baseline_job, kwargs, folder=folder, model=Baseline)
    (result,) = ctx.run_stage("baseline", [job])
    return Baseline.model_validate(result)
