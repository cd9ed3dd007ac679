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

import os
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from robustrl import __version__, activity
from robustrl.attacks.runner import AttackResult, SeedResult, seed_job, summarize, train_adversary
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
from robustrl.errors import ArtifactError, GameError, PolicyLoadError, RobustRLError, SpecError
from robustrl.executors import Job, run_jobs
from robustrl.jobs import RESULT, Inspection, JobFolder, content_key, run_job, victim_identity
from robustrl.specs import AttackSpec, AuditSpec, EvalSpec, VictimSpec
from robustrl.storage import inside, read_json, sha256_file, write_json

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
    """One pipeline run: the spec, its (opened, locked) run directory, and how it runs."""

    spec: AuditSpec
    out: Path
    progress: bool = True
    log: Callable[[str], None] = _log
    stages: list[Stage] = field(default_factory=list)
    #: Folders (relative to ``out``) of the single-job stages, recorded in the manifest.
    artifacts: dict[str, str] = field(default_factory=dict)
    #: sha256 of the stage summaries written by this process, recorded in the manifest.
    summaries: dict[str, str] = field(default_factory=dict)

    def job(self, rel: str, key: str, what: str) -> JobFolder:
        """The folder ``rel`` of the run directory for the job ``key``."""
        return JobFolder(self.out, rel, key, what)

    def write_summary(self, rel: str, data: Any) -> None:
        """A stage summary (``attacks/LABEL/result.json``), its digest kept for the manifest."""
        self.summaries[rel] = write_json(inside(self.out, rel), data)

    def run_stage(self, name: str, jobs: list[Job], totals: list[int] | None = None) -> list[Any]:
        """Run one stage's jobs on the executor; finished, verified jobs are reused.

        A job whose folder holds a finished result that fails verification is logged and run
        again (from its last checkpoint). With ``totals`` (timesteps per job) a terminal shows
        a live table of the jobs, read from their metrics files; the jobs' own progress lines
        are then silenced.
        """
        from robustrl.progress import StageDisplay, WatchedJob

        activity.set_stage(name)
        stage = Stage(name, len(jobs))
        found = [job.folder.inspect() if job.folder else Inspection("new") for job in jobs]
        reused = [f.state == "done" for f in found]
        stage.reused = sum(reused)
        for job, inspection in zip(jobs, found, strict=True):
            if inspection.state == "done":
                self.log(f"reuse {job.label} (finished earlier, verified)")
            elif job.folder is not None:
                job.folder.repair(inspection, self.log)
        self.log(f"stage {name}: {len(jobs)} jobs, {stage.reused} finished earlier")
        watched = [
            WatchedJob(job.label, job.folder.path, total)
            for job, total in zip(jobs, totals or [0] * len(jobs), strict=True)
            if total > 0 and job.folder is not None
        ]
        start = time.perf_counter()
        results: list[Any] = [f.result for f in found]
        todo = [i for i, again in enumerate(reused) if not again]
        with StageDisplay(name, watched, enabled=self.progress and bool(totals)) as display:
            if display.live:
                jobs = [
                    Job(j.label, j.fn, {**j.kwargs, "progress": False}, j.cpus, j.folder)
                    if "progress" in j.kwargs
                    else j
                    for j in jobs
                ]
            for job, again in zip(jobs, reused, strict=True):
                if again:
                    display.finished(job.label, "reused")

            def done(k: int, wall: float) -> None:
                display.finished(jobs[todo[k]].label, f"done in {wall:,.0f} s")

            ran = run_jobs([jobs[i] for i in todo], self.spec.executor, self.log, on_done=done)
        for i, value in zip(todo, ran, strict=True):
            results[i] = value
        stage.wall_s = round(time.perf_counter() - start, 2)
        self.stages.append(stage)
        activity.set_stage(None)
        return results


# -- the victim ------------------------------------------------------------------------------


def victim_seat(victim: VictimSpec) -> int:
    """The victim's seat: the spec's, else its card's, else 0 (loads the policy once).

    A victim that cannot be loaded or does not fit its game is a SpecError naming the field.
    """
    from robustrl.attacks.victim import load_victim
    from robustrl.games import make

    try:
        game = make(victim.game, num_envs=1)
    except GameError as exc:
        raise SpecError([f"victim.game: {exc}"]) from exc
    try:
        seat = load_victim(victim, game).seat
    except PolicyLoadError as exc:
        raise SpecError([f"victim.policy: {exc}"]) from exc
    finally:
        game.close()
    return seat


def baseline_job(
    victim: VictimSpec,
    seat: int,
    pools: dict[str, list[str]],
    evaluation: EvalSpec,
    folder: JobFolder,
) -> dict[str, Any]:
    """The victim against scripted players and the regular agents (training and held out)."""
    return run_job(folder, lambda: _baseline(victim, seat, pools, evaluation))


def _baseline(
    victim: VictimSpec, seat: int, pools: dict[str, list[str]], evaluation: EvalSpec
) -> dict[str, Any]:
    from robustrl.games.scripted import SCRIPTED
    from robustrl.policies.io import load_policy

    game = evaluation_game(victim.game, evaluation)
    mine = load_policy(victim.policy, game, seat).actor
    scripted: dict[str, Any] = {}
    for name in SCRIPTED:
        try:
            entry = generalization(mine, victim.game, seat, [name], evaluation, game)
        except (PolicyLoadError, GameError):  # a scripted player that does not fit (tracker)
            continue
        scripted[name] = _headline(entry)
    regulars = {
        part: generalization(mine, victim.game, seat, refs, evaluation, game) if refs else None
        for part, refs in pools.items()
    }
    game.close()
    return {"seat": seat, "scripted": scripted, "regulars": regulars}


def baseline_key(
    victim: VictimSpec, seat: int, pools: dict[str, list[str]], evaluation: EvalSpec
) -> str:
    """Content hash of the baseline evaluation's inputs (policies by their files)."""
    from robustrl.jobs import policy_identity

    identities = {part: [policy_identity(r) for r in refs] for part, refs in pools.items()}
    return content_key([victim_identity(victim), seat, identities, evaluation.digest()])


def _headline(entry: dict[str, Any]) -> dict[str, Any]:
    return {k: entry[k] for k in ("value", "ci", "wins", "episodes")}


def run_baseline(ctx: RunContext, seat: int, pools: RegularPools) -> dict[str, Any]:
    """Stage 1."""
    key = baseline_key(ctx.spec.victim, seat, pools.to_dict(), ctx.spec.evaluation)
    folder = ctx.job(f"baseline-{key[:10]}", key, "the baseline evaluation")
    ctx.artifacts["baseline"] = folder.rel
    job = Job(
        "baseline evaluation",
        baseline_job,
        {
            "victim": ctx.spec.victim,
            "seat": seat,
            "pools": pools.to_dict(),
            "evaluation": ctx.spec.evaluation,
            "folder": folder,
        },
        folder=folder,
    )
    (result,) = ctx.run_stage("baseline", [job])
    return result


# -- attacks ---------------------------------------------------------------------------------


def adversary_job(**kwargs: Any) -> dict[str, Any]:
    """One attack seed as a stage job (its JSON-ready result)."""
    return train_adversary(**kwargs).to_dict()


def attack_jobs(ctx: RunContext, attack: AttackSpec) -> list[Job]:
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
        jobs.append(Job(f"attack {attack.label} seed {seed}", adversary_job, kwargs, folder=folder))
    return jobs


def run_attacks(ctx: RunContext, attacks: list[AttackSpec] | None = None) -> list[AttackResult]:
    """Stage 2: all seeds of all attacks as one batch of parallel jobs."""
    spec = ctx.spec
    attacks = list(spec.attacks) if attacks is None else attacks
    jobs: list[Job] = []
    owners: list[int] = []
    for i, chosen in enumerate(attacks):
        made = attack_jobs(ctx, chosen)
        jobs += made
        owners += [i] * len(made)
    totals = [job.kwargs["attack"].timesteps for job in jobs]
    results = [SeedResult(**r) for r in ctx.run_stage("attacks", jobs, totals)]
    summaries = []
    for i, chosen in enumerate(attacks):
        mine = [r for r, owner in zip(results, owners, strict=True) if owner == i]
        summary = summarize(chosen, mine, spec.evaluation)
        ctx.write_summary(f"attacks/{chosen.label}/{RESULT}", summary.to_dict())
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
    jobs, keys = [], []
    for mix in defense.mixes:
        for seed in range(defense.seed, defense.seed + defense.seeds):
            key = inputs.key(mix, seed, ctx.out)
            label = f"defense mix {mix:.2f} seed {seed}"
            folder = ctx.job(f"defense/{mix_folder(mix)}-seed-{seed}-{key[:10]}", key, label)
            kwargs = {
                "inputs": inputs,
                "mix": mix,
                "seed": seed,
                "folder": folder,
                "progress": ctx.progress,
            }
            jobs.append(Job(label, defense_job, kwargs, folder=folder))
            keys.append((mix, seed))
    per_round = defense.timesteps + attack.timesteps
    totals = [defense.rounds * per_round] * len(jobs)
    results = ctx.run_stage("defense", jobs, totals)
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
    ctx.write_summary(f"defense/{RESULT}", summary)
    return summary


def defense_overrides(spec: AuditSpec, **values: Any) -> AuditSpec:
    """``spec`` with defense fields replaced (command-line flags), validated again.

    Errors name the flag (``--mix: ...``); call it before anything is written.
    """
    from pydantic import ValidationError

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


Checked = tuple[int, RegularPools]


def preflight(spec: AuditSpec) -> Checked:
    """Everything that can be checked before anything is written: the victim (its seat), the
    regular pools and the rollout budgets. Returns the seat and the pools."""
    seat = victim_seat(spec.victim)
    pools = check_pools(spec, seat)
    check_budgets(spec, seat)
    return seat, pools


#: Share of this machine's memory that one job's rollout buffers may take.
MEMORY_SHARE = 0.5


def _machine_memory() -> int | None:
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return None


def rollout_bytes(num_envs: int, num_steps: int, obs: int, action: int, guided: bool) -> int:
    """About how many bytes one rollout of PPO (and the guided attack's extras) holds."""
    per_step = 2 * obs + action + 8  # observations (and normalized copies), actions, scalars
    if guided:
        per_step += 4 * obs + 3 * action  # o_v, o_v(t+1), predictions; a_v, a_v(t+1), a_a
    return num_envs * num_steps * per_step * 4


def check_budgets(spec: AuditSpec, seat: int) -> None:
    """SpecError when a job's rollout would not fit in memory on this machine."""
    import numpy as np

    from robustrl.games import make

    memory = _machine_memory()
    if memory is None:
        return
    game = make(spec.victim.game, num_envs=1)
    sizes = [int(np.prod(space.shape or (1,))) for space in game.observation_spaces]
    actions = [int(np.prod(space.shape or (1,))) for space in game.action_spaces]
    game.close()
    obs = max(sizes)
    action = max(actions)
    settings = [
        (f"attacks[{i}].ppo", a.ppo, a.method == "guided") for i, a in enumerate(spec.attacks)
    ]
    if spec.defense is not None:
        settings.append(("defense.ppo", spec.defense.ppo, spec.defense.method == "guided"))
    for where, ppo, guided in settings:
        need = rollout_bytes(ppo.num_envs, ppo.num_steps, obs, action, guided)
        if need > MEMORY_SHARE * memory:
            raise SpecError(
                [
                    f"{where}: a rollout of {ppo.num_envs:,} envs x {ppo.num_steps:,} steps of "
                    f"{obs}-feature observations needs about {need / 2**30:,.1f} GiB, more than "
                    f"{MEMORY_SHARE:.0%} of this machine's {memory / 2**30:,.1f} GiB; lower "
                    "num_envs or num_steps"
                ]
            )


def defend(
    spec: AuditSpec,
    out: str | Path,
    progress: bool = True,
    log: Callable[[str], None] = _log,
    checked: Checked | None = None,
) -> dict[str, Any]:
    """Attack (the chosen attack only, when named), harden on the mix grid, re-attack, evaluate.

    ``out`` is an opened run directory (:func:`robustrl.rundir.open_run_dir`). Returns the
    defense summary (the ``--json`` output of ``robustrl defend``).
    """
    if spec.defense is None:
        raise RobustRLError("the spec has no defense section (defense: null)")
    ctx = RunContext(spec, Path(out), progress, log)
    seat, pools = checked or preflight(spec)
    baseline = run_baseline(ctx, seat, pools)
    wanted = [a for a in spec.attacks if a.label == spec.defense.attack] or list(spec.attacks)
    attack, chosen = defended_attack(spec, run_attacks(ctx, wanted))
    summary = run_defense(ctx, seat, pools, attack, chosen, baseline)
    write_manifest(ctx, seat)
    return summary


def attack_preflight(spec: AuditSpec, attacks: list[AttackSpec]) -> None:
    """What ``robustrl attack`` checks before anything is written: the victim, the budgets."""
    seat = victim_seat(spec.victim)
    check_budgets(spec.model_copy(update={"attacks": attacks, "defense": None}), seat)


def attack(
    spec: AuditSpec,
    attacks: list[AttackSpec],
    out: str | Path,
    progress: bool = True,
    log: Callable[[str], None] = _log,
) -> list[AttackResult]:
    """Only the attacks: every seed of ``attacks`` against the spec's victim, into ``out``
    (checked with :func:`attack_preflight` first)."""
    return run_attacks(RunContext(spec, Path(out), progress, log), attacks)


MANIFEST_FORMAT = "robustrl-manifest/1"


def write_manifest(
    ctx: RunContext, seat: int | None = None, wall_s: float | None = None
) -> dict[str, Any]:
    """``manifest.json``: the spec, versions, job folders, summary digests and stage timings."""
    import numpy
    import torch

    folders = sorted(
        p.parent.relative_to(ctx.out).as_posix() for p in ctx.out.rglob("job.json") if p.is_file()
    )
    manifest = {
        "format": MANIFEST_FORMAT,
        "robustrl": __version__,
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": numpy.__version__,
        "platform": platform.platform(),
        "spec": ctx.spec.model_dump(mode="json"),
        "spec_digest": ctx.spec.digest(),
        "jobs": folders,
        "summaries": dict(sorted(ctx.summaries.items())),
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
    victim: VictimSpec, seat: int, adversary: str, seed: int, folder: JobFolder
) -> dict[str, Any]:
    """The report's episode of the best adversary against the victim (cached by content)."""
    from robustrl.showcase import episode_showcase

    def compute() -> dict[str, Any]:
        shown = episode_showcase(victim, seat, str(folder.resolve(adversary)), seed)
        if shown.get("saliency"):
            shown["saliency"]["adversary"] = adversary
        return shown

    return run_job(folder, compute)


def showcase_key(victim: VictimSpec, seat: int, adversary: Path, seed: int) -> str:
    """Content hash of the showcase episode's inputs (the adversary by its weights)."""
    return content_key([victim_identity(victim), seat, sha256_file(adversary), seed])


def run_showcase(ctx: RunContext, seat: int, best: AttackResult) -> dict[str, Any]:
    """Stage 4: the best seed's adversary of the strongest attack, one episode."""
    top = max(best.per_seed, key=lambda r: r["final"]["win_rate"])
    seed = ctx.spec.evaluation.seed + 99_991
    key = showcase_key(ctx.spec.victim, seat, inside(ctx.out, top["adversary"]), seed)
    folder = ctx.job(f"showcase-{key[:10]}", key, "the showcase episode")
    ctx.artifacts["showcase"] = folder.rel
    job = Job(
        "showcase episode",
        showcase_job,
        {
            "victim": ctx.spec.victim,
            "seat": seat,
            "adversary": top["adversary"],
            "seed": seed,
            "folder": folder,
        },
        folder=folder,
    )
    (result,) = ctx.run_stage("showcase", [job])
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


def read_manifest(out: Path) -> dict[str, Any]:
    """The run's manifest; ArtifactError naming it when it is missing or damaged."""
    path = out / MANIFEST
    if not path.is_file():
        raise ArtifactError(
            f"{out}: has no {MANIFEST} (the audit did not finish); rerun it with --resume"
        )
    manifest = read_json(path, "run manifest")
    if not isinstance(manifest, dict) or not isinstance(manifest.get("spec"), dict):
        raise ArtifactError(f"{path}: the run manifest is malformed; rerun the audit with --resume")
    return manifest


def verify_run(out: str | Path) -> dict[str, Any]:
    """Check every finished job and stage summary of a run against its recorded digests.

    Returns the manifest; ArtifactError naming the first file that does not verify (a
    hardened victim, an adversary, a result), so a report is never built from damaged files.
    """
    out = Path(out)
    manifest = read_manifest(out)
    problems = []
    for rel in manifest.get("jobs", []):
        record_path = inside(out, rel) / "job.json"
        try:
            record = read_json(record_path, "job record")
            key = record["key"]
        except (ArtifactError, KeyError, TypeError):
            problems.append(f"{record_path}: the job record is missing or damaged")
            continue
        found = JobFolder(out, rel, key).inspect()
        if found.state != "done":
            problems += [f"{path}: {problem}" for path, problem in found.problems] or [
                f"{inside(out, rel)}: the job did not finish"
            ]
    for rel, digest in manifest.get("summaries", {}).items():
        path = inside(out, rel)
        if not path.is_file() or sha256_file(path) != digest:
            problems.append(f"{path}: does not match the digest in {MANIFEST}")
    if problems:
        shown = "\n  ".join(problems[:10])
        more = f"\n  ... and {len(problems) - 10} more" if len(problems) > 10 else ""
        raise ArtifactError(
            f"{out}: files of this run fail verification:\n  {shown}{more}\nrerun the audit "
            "with --resume to recompute them"
        )
    return manifest


def assemble_results(out: str | Path) -> dict[str, Any]:
    """``results.json`` rebuilt from a run directory's verified artifacts (``robustrl report``)."""
    out = Path(out)
    manifest = verify_run(out)
    try:
        spec = AuditSpec.model_validate(manifest["spec"])
    except Exception as exc:
        raise ArtifactError(f"{out / MANIFEST}: its spec does not validate ({exc})") from exc

    def read(rel: str, what: str) -> Any:
        path = inside(out, rel)
        if not path.is_file():
            raise ArtifactError(f"{out}: the {what} result is missing ({path}); rerun the audit")
        return read_json(path, f"{what} result")

    attacks = [read(f"attacks/{a.label}/{RESULT}", f"attack {a.label}") for a in spec.attacks]
    defense = read(f"defense/{RESULT}", "defense") if spec.defense is not None else None
    artifacts = manifest.get("artifacts", {})
    showcase_path = inside(out, artifacts.get("showcase", "showcase")) / RESULT
    showcase = read_json(showcase_path, "showcase") if showcase_path.is_file() else {}
    return {
        "format": "robustrl-results/1",
        "verdict": verdict(attacks, defense, spec.evaluation),
        "victim": {**spec.victim.model_dump(mode="json"), "seat": manifest.get("victim_seat")},
        "baseline": read(f"{artifacts.get('baseline', 'baseline')}/{RESULT}", "baseline"),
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
    progress: bool = True,
    log: Callable[[str], None] = _log,
    checked: Checked | None = None,
) -> dict[str, Any]:
    """The whole audit into ``out`` (an opened run directory); returns ``results.json``'s content.

    Finished, verified jobs are reused; interrupted ones continue from their checkpoints.
    """
    ctx = RunContext(spec, Path(out), progress, log)
    start = time.perf_counter()
    seat, pools = checked or preflight(spec)
    baseline = run_baseline(ctx, seat, pools)
    attack_results = run_attacks(ctx)
    if spec.defense is not None:
        chosen_attack, chosen = defended_attack(spec, attack_results)
        run_defense(ctx, seat, pools, chosen_attack, chosen, baseline)
    run_showcase(ctx, seat, strongest(attack_results))
    write_manifest(ctx, seat, time.perf_counter() - start)
    from robustrl.report import write_report

    results = assemble_results(ctx.out)
    for path in write_report(results, ctx.out, spec.report.formats):
        log(f"wrote {path}")
    return results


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
