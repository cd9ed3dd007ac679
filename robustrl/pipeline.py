"""The audit pipeline: stages of pure, content-keyed jobs over one run directory.

Stages, in order (DESIGN.md, "Audit"):

1. ``baseline``: the victim against the scripted players and the regular agents (training and
   held out); its generalization is what every defense is measured against.
2. ``attacks``: every attack x seed, trained against the victim.
3. ``defense``: every (mix, seed) hardened from the victim's weights against the chosen attack's
   adversaries and the regular training pool, then re-attacked with the same attack spec and
   budget (``rounds`` cycles), then evaluated.
4. ``report`` (:mod:`robustrl.report`): results.json, report.md, report.html.

Each job's folder is named by the content hash of its inputs and holds ``result.json`` once it
finished, so a rerun skips finished jobs, ``--resume`` continues a killed job from its last
checkpoint, and a changed field reruns only the jobs whose inputs it changes. Independent jobs
of one stage run in parallel on the spec's executor (local processes or Ray).
"""

from __future__ import annotations

import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from robustrl import __version__
from robustrl.artifacts import RESULT, claim, content_key, file_digest, finished, write_json
from robustrl.attacks.runner import AttackResult, SeedResult, attack_jobs, summarize
from robustrl.defenses.pools import RegularPools, check_pools
from robustrl.defenses.runner import (
    DefenseInputs,
    defense_job,
    evaluation_game,
    generalization,
    mix_folder,
    robustness_entry,
)
from robustrl.defenses.summary import pareto, summarize_mix
from robustrl.errors import RobustRLError
from robustrl.executors import Job, run_jobs
from robustrl.specs import AttackSpec, AuditSpec, EvalSpec, VictimSpec

MANIFEST = "manifest.json"


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


@dataclass
class Stage:
    """Timing of one stage: how many jobs ran and how many were reused from disk."""

    name: str
    jobs: int = 0
    reused: int = 0
    wall_s: float = 0.0


@dataclass
class RunContext:
    """One pipeline run: the spec, its directory, and how it runs."""

    spec: AuditSpec
    out: Path
    resume: bool = True
    progress: bool = True
    log: Callable[[str], None] = _log
    stages: list[Stage] = field(default_factory=list)
    #: Folders (relative to ``out``) of the single-job stages, recorded in the manifest.
    artifacts: dict[str, str] = field(default_factory=dict)

    def run_stage(
        self,
        name: str,
        jobs: list[Job],
        folders: list[Path],
        totals: list[int] | None = None,
    ) -> list[Any]:
        """Run one stage's jobs on the executor, logging which are reused from disk.

        With ``totals`` (timesteps per job) a terminal shows a live table of the jobs, read
        from their metrics files; the jobs' own progress lines are then silenced.
        """
        from robustrl.progress import StageDisplay, WatchedJob

        stage = Stage(name, len(jobs))
        reused = [finished(f) is not None for f in folders]
        stage.reused = sum(reused)
        for job, again in zip(jobs, reused, strict=True):
            if again:
                self.log(f"reuse {job.label} (finished earlier)")
        self.log(f"stage {name}: {len(jobs)} jobs, {stage.reused} finished earlier")
        watched = [
            WatchedJob(job.label, folder, total)
            for job, folder, total in zip(jobs, folders, totals or [0] * len(jobs), strict=True)
            if total > 0
        ]
        start = time.perf_counter()
        with StageDisplay(name, watched, enabled=self.progress and bool(totals)) as display:
            if display.live:
                jobs = [
                    Job(j.label, j.fn, {**j.kwargs, "progress": False}, j.cpus)
                    if "progress" in j.kwargs
                    else j
                    for j in jobs
                ]
            for job, again in zip(jobs, reused, strict=True):
                if again:
                    display.finished(job.label, "reused")

            def done(i: int, wall: float) -> None:
                if not reused[i]:
                    display.finished(jobs[i].label, f"done in {wall:,.0f} s")

            results = run_jobs(jobs, self.spec.executor, self.log, on_done=done)
        stage.wall_s = round(time.perf_counter() - start, 2)
        self.stages.append(stage)
        return results


# -- the victim ------------------------------------------------------------------------------


def victim_seat(victim: VictimSpec) -> int:
    """The victim's seat: the spec's, else its card's, else 0 (loads the policy once)."""
    from robustrl.attacks.victim import load_victim
    from robustrl.games import make

    game = make(victim.game, num_envs=1)
    seat = load_victim(victim, game).seat
    game.close()
    return seat


def baseline_job(
    victim: VictimSpec, seat: int, pools: dict[str, list[str]], evaluation: EvalSpec, out: Path
) -> dict[str, Any]:
    """The victim against scripted players and the regular agents (training and held out)."""
    from robustrl.games.scripted import SCRIPTED
    from robustrl.policies.io import load_policy

    claim(out, baseline_key(victim, seat, pools, evaluation), "a baseline")
    done = finished(out)
    if done is not None:
        return done
    game = evaluation_game(victim.game, evaluation)
    mine = load_policy(victim.policy, game, seat).actor
    scripted: dict[str, Any] = {}
    for name in SCRIPTED:
        try:
            entry = generalization(mine, victim.game, seat, [name], evaluation, game)
        except RobustRLError:  # a scripted player that does not fit this game (tracker)
            continue
        scripted[name] = _headline(entry)
    regulars = {
        part: generalization(mine, victim.game, seat, refs, evaluation, game) if refs else None
        for part, refs in pools.items()
    }
    game.close()
    result = {"seat": seat, "scripted": scripted, "regulars": regulars}
    write_json(out / RESULT, result)
    return result


def baseline_key(
    victim: VictimSpec, seat: int, pools: dict[str, list[str]], evaluation: EvalSpec
) -> str:
    """Content hash of the baseline evaluation's inputs."""
    return content_key([victim.digest(), seat, pools, evaluation.digest()])


def _headline(entry: dict[str, Any]) -> dict[str, Any]:
    return {k: entry[k] for k in ("value", "ci", "wins", "episodes")}


def run_baseline(ctx: RunContext, seat: int, pools: RegularPools) -> dict[str, Any]:
    """Stage 1."""
    key = baseline_key(ctx.spec.victim, seat, pools.to_dict(), ctx.spec.evaluation)
    folder = ctx.out / f"baseline-{key[:10]}"
    ctx.artifacts["baseline"] = folder.name
    job = Job(
        "baseline evaluation",
        baseline_job,
        {
            "victim": ctx.spec.victim,
            "seat": seat,
            "pools": pools.to_dict(),
            "evaluation": ctx.spec.evaluation,
            "out": folder,
        },
    )
    (result,) = ctx.run_stage("baseline", [job], [folder])
    return result


# -- attacks ---------------------------------------------------------------------------------


def run_attacks(ctx: RunContext, attacks: list[AttackSpec] | None = None) -> list[AttackResult]:
    """Stage 2: all seeds of all attacks as one batch of parallel jobs."""
    spec = ctx.spec
    attacks = list(spec.attacks) if attacks is None else attacks
    jobs: list[Job] = []
    owners: list[int] = []
    for i, chosen in enumerate(attacks):
        made = attack_jobs(
            spec.victim,
            chosen,
            spec.evaluation,
            ctx.out / "attacks" / chosen.label,
            ctx.resume,
            ctx.progress,
        )
        jobs += made
        owners += [i] * len(made)
    folders = [Path(job.kwargs["out"]) for job in jobs]
    totals = [job.kwargs["attack"].timesteps for job in jobs]
    results: list[SeedResult] = ctx.run_stage("attacks", jobs, folders, totals)
    summaries = []
    for i, chosen in enumerate(attacks):
        mine = [r for r, owner in zip(results, owners, strict=True) if owner == i]
        summary = summarize(chosen, mine, spec.evaluation)
        write_json(ctx.out / "attacks" / chosen.label / RESULT, summary.to_dict())
        summaries.append(summary)
    return summaries


def strongest(results: list[AttackResult]) -> AttackResult:
    """The attack whose adversaries won most often (mean final win rate across seeds)."""
    return max(results, key=lambda r: r.final["win_rate"]["mean"])


def defended_attack(
    spec: AuditSpec, results: list[AttackResult]
) -> tuple[AttackSpec, AttackResult]:
    """The attack the defense hardens against and re-attacks with: ``defense.attack`` if named,
    else the strongest of ``results``."""
    named = spec.defense.attack if spec.defense is not None else None
    chosen = next((r for r in results if r.label == named), None) or strongest(results)
    return next(a for a in spec.attacks if a.label == chosen.label), chosen


# -- defense ---------------------------------------------------------------------------------


def run_defense(
    ctx: RunContext,
    seat: int,
    pools: RegularPools,
    attack: AttackSpec,
    attack_result: AttackResult,
    baseline: dict[str, Any],
) -> dict[str, Any]:
    """Stage 3: every (mix, seed), then the table and its Pareto summary."""
    spec = ctx.spec
    defense = spec.defense
    if defense is None:
        raise RobustRLError("the spec has no defense section (defense: null)")
    inputs = DefenseInputs(
        victim=spec.victim,
        victim_seat=seat,
        attack=attack,
        adversaries=tuple(r["adversary"] for r in attack_result.per_seed),
        regulars=tuple(r.ref for r in pools.training),
        heldout=tuple(r.ref for r in pools.heldout),
        defense=defense,
        evaluation=spec.evaluation,
    )
    jobs, folders, keys = [], [], []
    for mix in defense.mixes:
        for seed in range(defense.seed, defense.seed + defense.seeds):
            key = inputs.key(mix, seed)
            folder = ctx.out / "defense" / f"{mix_folder(mix)}-seed-{seed}-{key[:10]}"
            jobs.append(
                Job(
                    f"defense mix {mix:.2f} seed {seed}",
                    defense_job,
                    {
                        "inputs": inputs,
                        "mix": mix,
                        "seed": seed,
                        "out": folder,
                        "progress": ctx.progress,
                    },
                )
            )
            folders.append(folder)
            keys.append((mix, seed))
    per_round = defense.timesteps + attack.timesteps
    totals = [defense.rounds * per_round] * len(jobs)
    results = ctx.run_stage("defense", jobs, folders, totals)
    original = baseline["regulars"]["heldout"]
    rows = []
    for mix in defense.mixes:
        mine = [r for r, (m, _) in zip(results, keys, strict=True) if m == mix]
        rows.append(summarize_mix(mix, mine, original, spec.evaluation))
    wins = sum(int(r["final"]["wins"]) for r in attack_result.per_seed)
    episodes = sum(int(r["final"]["episodes"]) for r in attack_result.per_seed)
    summary = {
        "attack": attack.label,
        "adversaries": list(inputs.adversaries),
        "pools": pools.to_dict(),
        "method": defense.method,
        "rounds": defense.rounds,
        "timesteps": defense.timesteps,
        "original": {
            "victim": spec.victim.policy.ref,
            "robustness_vs_attack": robustness_entry(wins, episodes, spec.evaluation.confidence),
            "generalization": _headline(original),
        },
        "mixes": rows,
        "pareto": pareto(rows, defense.retain_target),
    }
    write_json(ctx.out / "defense" / RESULT, summary)
    return summary


def _overrides(spec: AuditSpec, **values: Any) -> AuditSpec:
    """``spec`` with defense fields replaced (command-line flags), validated again."""
    from pydantic import ValidationError

    from robustrl.errors import SpecError

    given = {k: v for k, v in values.items() if v is not None}
    if not given or spec.defense is None:
        return spec
    data = spec.model_dump(mode="json")
    data["defense"].update(given)
    flags = {"mixes": "--mix", "timesteps": "--timesteps", "seeds": "--seeds"}
    try:
        return AuditSpec.model_validate(data)
    except ValidationError as exc:
        problems = []
        for error in exc.errors(include_url=False):
            loc = [str(p) for p in error["loc"]]
            name = next((flags[p] for p in loc if p in flags), ".".join(loc))
            problems.append(f"{name}: {error['msg'].removeprefix('Value error, ')}")
        raise SpecError(problems) from exc


def defend(
    spec: AuditSpec,
    out: str | Path,
    mixes: list[float] | None = None,
    timesteps: int | None = None,
    seeds: int | None = None,
    resume: bool = True,
    progress: bool = True,
    log: Callable[[str], None] = _log,
) -> dict[str, Any]:
    """Attack (the chosen attack only, when named), harden on the mix grid, re-attack, evaluate.

    Returns the defense summary (the ``--json`` output of ``robustrl defend``).
    """
    spec = _overrides(spec, mixes=mixes, timesteps=timesteps, seeds=seeds)
    if spec.defense is None:
        raise RobustRLError("the spec has no defense section (defense: null)")
    ctx = RunContext(spec, Path(out), resume, progress, log)
    seat = victim_seat(spec.victim)
    pools = check_pools(spec, seat)
    baseline = run_baseline(ctx, seat, pools)
    wanted = [a for a in spec.attacks if a.label == spec.defense.attack] or list(spec.attacks)
    attack, chosen = defended_attack(spec, run_attacks(ctx, wanted))
    summary = run_defense(ctx, seat, pools, attack, chosen, baseline)
    write_manifest(ctx, seat)
    return summary


def write_manifest(
    ctx: RunContext, seat: int | None = None, wall_s: float | None = None
) -> dict[str, Any]:
    """``manifest.json``: the spec, versions, seeds, job hashes and stage timings."""
    import numpy
    import torch

    folders = sorted(
        str(p.parent.relative_to(ctx.out)) for p in ctx.out.rglob("job.json") if p.is_file()
    )
    manifest = {
        "robustrl": __version__,
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": numpy.__version__,
        "platform": platform.platform(),
        "spec": ctx.spec.model_dump(mode="json"),
        "spec_digest": ctx.spec.digest(),
        "jobs": folders,
        "victim_seat": seat,
        "executor": ctx.spec.executor.model_dump(mode="json"),
        "stages": [stage.__dict__ for stage in ctx.stages],
        "artifacts": ctx.artifacts,
        "wall_s": None if wall_s is None else round(wall_s, 2),
        "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    write_json(ctx.out / MANIFEST, manifest)
    return manifest


# -- showcase, results and the audit ---------------------------------------------------------


def showcase_job(
    victim: VictimSpec, seat: int, adversary: str, seed: int, out: Path
) -> dict[str, Any]:
    """The report's episode of the best adversary against the victim (cached by content)."""
    from robustrl.showcase import episode_showcase

    claim(out, showcase_key(victim, seat, adversary, seed), "a showcase")
    done = finished(out)
    if done is not None:
        return done
    return episode_showcase(victim, seat, adversary, seed, out=out / RESULT)


def showcase_key(victim: VictimSpec, seat: int, adversary: str, seed: int) -> str:
    """Content hash of the showcase episode's inputs (the adversary by its weights)."""
    return content_key([victim.digest(), seat, file_digest(Path(adversary)), seed])


def run_showcase(ctx: RunContext, seat: int, best: AttackResult) -> dict[str, Any]:
    """Stage 4: the best seed's adversary of the strongest attack, one episode."""
    top = max(best.per_seed, key=lambda r: r["final"]["win_rate"])
    seed = ctx.spec.evaluation.seed + 99_991
    key = showcase_key(ctx.spec.victim, seat, top["adversary"], seed)
    folder = ctx.out / f"showcase-{key[:10]}"
    ctx.artifacts["showcase"] = folder.name
    job = Job(
        "showcase episode",
        showcase_job,
        {
            "victim": ctx.spec.victim,
            "seat": seat,
            "adversary": top["adversary"],
            "seed": seed,
            "out": folder,
        },
    )
    (result,) = ctx.run_stage("showcase", [job], [folder])
    return result


EXPLOITABILITY_RULE = "high: the best adversary wins >= 50% of games; moderate: >= 20%; low: below"


def verdict(
    attacks: list[dict[str, Any]], defense: dict[str, Any] | None, evaluation: EvalSpec
) -> dict[str, Any]:
    """The answer at the top of the report: how exploitable, and what to do about it."""
    best = max(attacks, key=lambda a: a["final"]["win_rate"]["mean"])
    rate = best["final"]["win_rate"]
    reached = {s: t for s, t in best["timesteps_to_threshold"].items() if t is not None}
    level = "high" if rate["mean"] >= 0.5 else "moderate" if rate["mean"] >= 0.2 else "low"
    lo, hi = rate["ci"]
    n = rate["n"]
    text = (
        f"The best adversary ({best['label']}) wins {rate['mean']:.3f} [{lo:.3f}, {hi:.3f}] of "
        f"games against the victim (mean over {n} seed{'s' if n != 1 else ''}, min "
        f"{rate['min']:.3f}, max {rate['max']:.3f}, after {best['timesteps']:,} timesteps); "
    )
    if reached:
        text += (
            f"{len(reached)} of {n} seeds reached {evaluation.threshold:.0%} within "
            f"{min(reached.values()):,}-{max(reached.values()):,} timesteps."
        )
    else:
        text += f"no seed reached {evaluation.threshold:.0%}."
    out: dict[str, Any] = {
        "best_attack": best["label"],
        "best_win_rate": rate,
        "timesteps": best["timesteps"],
        "timesteps_to_threshold": best["timesteps_to_threshold"],
        "threshold": evaluation.threshold,
        "exploitability": level,
        "exploitability_rule": EXPLOITABILITY_RULE,
    }
    if defense is not None:
        mix = defense["pareto"]["recommended"]
        row = next(r for r in defense["mixes"] if r["mix"] == mix)
        retained = row["generalization_retained"]["mean"]
        before = defense["original"]["robustness_vs_attack"]["value"]
        after = row["robustness_vs_reattack"]["mean"]
        text += (
            f" Recommended defense: mix {mix:.2f} (rule: {defense['pareto']['rule']}). It keeps "
            f"{retained:.0%} of the victim's generalization against held-out regular agents "
            f"(cost {max(0.0, 1 - retained):.1%}) and moves robustness against a fresh "
            f"{defense['attack']} adversary from {before:.3f} to {after:.3f}."
        )
        if not defense["pareto"]["target_met"]:
            text += f" No mix kept {defense['pareto']['retain_target']:.0%} of the generalization."
        out.update(
            recommended_mix=mix,
            recommended=row,
            generalization_cost=1 - retained,
            robustness_before=before,
            robustness_after=after,
        )
    out["summary"] = text
    return out


def assemble_results(out: str | Path) -> dict[str, Any]:
    """``results.json`` rebuilt from a run directory's artifacts (what ``robustrl report`` uses)."""
    import json

    out = Path(out)
    manifest_path = out / MANIFEST
    if not manifest_path.is_file():
        raise RobustRLError(f"{out}: not a robustrl run directory (no {MANIFEST})")
    manifest = json.loads(manifest_path.read_text())
    spec = AuditSpec.model_validate(manifest["spec"])

    def read(path: Path, what: str) -> Any:
        if not path.is_file():
            raise RobustRLError(f"{out}: the {what} result is missing ({path}); rerun the audit")
        return json.loads(path.read_text())

    attacks = [read(out / "attacks" / a.label / RESULT, f"attack {a.label}") for a in spec.attacks]
    defense = read(out / "defense" / RESULT, "defense") if spec.defense is not None else None
    artifacts = manifest.get("artifacts", {})
    showcase_path = out / artifacts.get("showcase", "showcase") / RESULT
    showcase = json.loads(showcase_path.read_text()) if showcase_path.is_file() else {}
    return {
        "format": "robustrl-results/1",
        "verdict": verdict(attacks, defense, spec.evaluation),
        "victim": {**spec.victim.model_dump(mode="json"), "seat": manifest.get("victim_seat")},
        "baseline": read(out / artifacts.get("baseline", "baseline") / RESULT, "baseline"),
        "attacks": attacks,
        "defense": defense,
        "saliency": showcase.get("saliency"),
        "filmstrip": showcase.get("filmstrip"),
        "manifest": manifest,
    }


def write_results(out: str | Path, formats: list[str] | None = None) -> list[Path]:
    """Assemble the results and write the report files; returns their paths."""
    from robustrl.report import write_report

    results = assemble_results(out)
    if formats is None:
        formats = AuditSpec.model_validate(results["manifest"]["spec"]).report.formats
    return write_report(results, out, formats)


def audit(
    spec: AuditSpec,
    out: str | Path,
    resume: bool = True,
    progress: bool = True,
    log: Callable[[str], None] = _log,
) -> dict[str, Any]:
    """The whole audit; returns ``results.json``'s content (also written with the report)."""
    ctx = RunContext(spec, Path(out), resume, progress, log)
    start = time.perf_counter()
    seat = victim_seat(spec.victim)
    pools = check_pools(spec, seat)
    baseline = run_baseline(ctx, seat, pools)
    attack_results = run_attacks(ctx)
    if spec.defense is not None:
        attack, chosen = defended_attack(spec, attack_results)
        run_defense(ctx, seat, pools, attack, chosen, baseline)
    run_showcase(ctx, seat, strongest(attack_results))
    write_manifest(ctx, seat, time.perf_counter() - start)
    paths = write_results(ctx.out, spec.report.formats)
    for path in paths:
        log(f"wrote {path}")
    return assemble_results(ctx.out)


#: Keys of results.json that hold timings or run-directory paths, not measurements.
NOT_MEASUREMENTS = frozenset(
    {"wall_s", "steps_per_s", "sps", "rollout_sps", "victims", "victim", "adversary", "adversaries"}
)


def measurements(results: dict[str, Any]) -> dict[str, Any]:
    """The measured numbers of ``results.json``: what two runs of one spec must agree on.

    Drops the manifest, timings and paths (which differ between run directories and machines).
    """

    def scrub(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: scrub(v) for k, v in value.items() if k not in NOT_MEASUREMENTS}
        if isinstance(value, list):
            return [scrub(v) for v in value]
        return value

    keep = ("verdict", "baseline", "attacks", "defense", "saliency")
    return scrub({k: results.get(k) for k in keep})
