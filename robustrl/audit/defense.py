"""Stage ``defense``: every (mix, seed) hardened, re-attacked and measured; then the table.

One job per (mix, seed), in a folder keyed by the content of its inputs
(``defense/mix-0.50-seed-S-KEY``). For ``rounds: K`` the job runs K cycles:

1. harden the victim (from the previous round's weights) on the episode mix
   (:func:`robustrl.defenses.hardening.harden_round`) and save it as a normal policy (a
   content-keyed job of its own, ``round-R``);
2. train a *fresh* adversary against it with the defended attack's spec and budget (the
   re-attack, itself a content-keyed job nested in the round's folder), which joins the
   adversary pool of the next round.

The stage runs each round's hardening ahead as a separate job that the rest of the chain waits
for (:func:`hardening_job`), so that three (mix, seed) chains on two cores do not leave one core
idle while the last chain runs alone; every step seeds itself, so the split changes no number.

The job then measures the final hardened victim: robustness against the original adversaries
and against its own re-attack (1 - the adversary's win rate), and generalization against the
held-out regular agents that no defense saw. The stage summarizes each mix across seeds and
names the Pareto frontier and the recommended mix.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from robustrl.audit.attacks import adversary_job, job_key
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
from robustrl.defenses.hardening import (
    VICTIM_FILE,
    DefenseInputs,
    harden_round,
    mix_folder,
    save_hardened,
)
from robustrl.defenses.pools import RegularPools, load_regular
from robustrl.defenses.summary import pareto, summarize_mix
from robustrl.errors import RobustRLError
from robustrl.evaluation.measures import (
    game_for,
    generalization,
    headline,
    load_opponents,
    robustness,
    robustness_entry,
)
from robustrl.games import make
from robustrl.policies.actor import TorchActor
from robustrl.policies.actor_critic import ActorCritic
from robustrl.policies.io import LoadedPolicy, load_policy
from robustrl.results import AttackResult, Baseline, DefenseJobResult, DefenseSummary
from robustrl.specs import AttackSpecBase, PolicyRef, VictimSpec
from robustrl.storage import inside, sha256_file


def defense_key(inputs: DefenseInputs, mix: float, seed: int, root: Path) -> str:
    """Content hash of one (mix, seed) job (policies by the bytes of their files)."""
    defense = inputs.defense.model_dump(mode="json")
    for varying in ("mixes", "seeds", "seed"):
        defense.pop(varying, None)
    return content_key(
        {
            "victim": victim_identity(inputs.victim),
            "seat": inputs.victim_seat,
            "attack": inputs.attack.digest(),
            "adversaries": [sha256_file(inside(root, p)) for p in inputs.adversaries],
            "regulars": [policy_identity(r) for r in inputs.regulars],
            "heldout": [policy_identity(r) for r in inputs.heldout],
            "defense": defense,
            "evaluation": inputs.evaluation.digest(),
            "mix": mix,
            "seed": seed,
        }
    )


def defense_job(
    inputs: DefenseInputs, mix: float, seed: int, folder: JobFolder, progress: bool = True
) -> dict[str, Any]:
    """Harden, re-attack and measure one (mix, seed); reused when finished and verified.

    Every round's hardening and re-attack is a job of its own nested in ``folder``, so the
    stage may run the first steps ahead as separate jobs (:func:`hardening_job`) and this one
    reuses them.
    """

    def compute() -> dict[str, Any]:
        measured = _defend(inputs, mix, seed, folder, progress)
        return DefenseJobResult.model_validate(measured).model_dump(mode="json")

    return run_job(folder, compute)


def hardening_job(
    inputs: DefenseInputs,
    mix: float,
    seed: int,
    folder: JobFolder,
    round_index: int,
    progress: bool = True,
) -> dict[str, Any]:
    """The rounds of one (mix, seed) up to round ``round_index``'s hardened victim (earlier
    rounds reused): a step the stage runs ahead of :func:`defense_job`."""
    chain = _rounds(inputs, mix, seed, folder, progress, through=round_index)
    return chain.hardened[-1]


@dataclass
class _Chain:
    """The rounds of one (mix, seed) as far as they went."""

    hardened: list[dict[str, Any]] = field(default_factory=list)
    rounds: list[dict[str, Any]] = field(default_factory=list)


def _rounds(
    inputs: DefenseInputs,
    mix: float,
    seed: int,
    folder: JobFolder,
    progress: bool,
    through: int | None = None,
) -> _Chain:
    """Harden and re-attack round after round (each step a reusable job); with ``through``,
    stop once that round's victim is hardened."""
    pool = list(inputs.adversaries)  # relative to the run directory
    chain = _Chain()
    for r in range(1, inputs.defense.rounds + 1):
        previous = chain.hardened[-1] if chain.hardened else None
        hardened = _harden(inputs, mix, seed, r, pool, previous, folder, progress)
        chain.hardened.append(hardened)
        if r == through:
            break
        reattack = _reattack(
            inputs, folder.resolve(hardened["victim"]), mix, seed, r, folder, progress
        )
        chain.rounds.append(
            {
                "round": r,
                "victim": hardened["victim"],
                "retrain": hardened["retrain"],
                "reattack": {
                    "adversary": reattack["adversary"],
                    "final": reattack["final"],
                    "timesteps_to_threshold": reattack["timesteps_to_threshold"],
                    "curve": reattack["curve"],
                },
            }
        )
        pool.append(reattack["adversary"])
    return chain


def _harden(
    inputs: DefenseInputs,
    mix: float,
    seed: int,
    round_index: int,
    pool: list[str],
    previous: dict[str, Any] | None,
    folder: JobFolder,
    progress: bool,
) -> dict[str, Any]:
    """Round ``round_index``'s hardened victim, in its own job (``round-R`` of the defense
    job's folder) keyed by the defense job, the round, and the bytes of the victim it starts
    from and of the adversary pool."""
    start = folder.resolve(previous["victim"]) if previous is not None else None
    key = content_key(
        {
            "defense": folder.key,
            "round": round_index,
            "start": sha256_file(start) if start is not None else None,
            "pool": [sha256_file(folder.resolve(p)) for p in pool],
        }
    )
    what = f"hardening of mix {mix:.2f} seed {seed} round {round_index}"
    job = folder.child(f"round-{round_index}", key, what)
    earlier = int(previous["timesteps"]) if previous is not None else 0

    def compute() -> dict[str, Any]:
        victim, seat = inputs.victim, inputs.victim_seat
        with make(victim.game, num_envs=1) as probe:
            base = load_policy(victim.policy, probe, seat)
            if base.module is None:
                raise RobustRLError(
                    f"victim.policy: {victim.policy.ref} is not a trainable network (scripted, "
                    "TorchScript or Python policies cannot be retrained); give a robustrl or "
                    "SB3 policy"
                )
            policy = base.module
            if start is not None:  # later rounds go on from the previous round's weights
                policy = _module(load_policy(PolicyRef(ref=str(start)), probe, seat))
            regulars = {
                ref: load_regular(
                    PolicyRef(ref=ref), probe, victim.game, 1 - seat, "defense.regulars"
                ).actor
                for ref in inputs.regulars
            }
            adversaries = {
                f"adversary-{i}": load_policy(
                    PolicyRef(ref=str(folder.resolve(p))), probe, 1 - seat
                ).actor
                for i, p in enumerate(pool)
            }
            policy, retrained = harden_round(
                policy, inputs, mix, seed, round_index, adversaries, regulars, job.path, progress
            )
            timesteps = earlier + retrained.timesteps
            path = save_hardened(
                policy,
                job.path / VICTIM_FILE,
                probe,
                base.card,
                inputs,
                mix,
                seed,
                round_index,
                pool,
                timesteps,
            )
        return {
            "victim": folder.relative(path),
            "retrain": retrained.__dict__,
            "timesteps": timesteps,
        }

    return run_job(job, compute)


def _module(loaded: LoadedPolicy) -> ActorCritic:
    assert loaded.module is not None  # saved by this stage: a robustrl network
    return loaded.module


def _defend(
    inputs: DefenseInputs, mix: float, seed: int, folder: JobFolder, progress: bool
) -> dict[str, Any]:
    seat = inputs.victim_seat
    chain = _rounds(inputs, mix, seed, folder, progress)
    final = chain.hardened[-1]
    last = chain.rounds[-1]["reattack"]["final"]
    evaluation = inputs.evaluation
    with game_for(inputs.victim.game, evaluation) as game:
        saved = PolicyRef(ref=str(folder.resolve(final["victim"])))
        policy = _module(load_policy(saved, game, seat))
        hardened = TorchActor(policy, policy.is_discrete)
        originals = {
            p: load_policy(PolicyRef(ref=str(folder.resolve(p))), game, 1 - seat).actor
            for p in inputs.adversaries
        }
        heldout = load_opponents(inputs.heldout, game, 1 - seat, seed=evaluation.seed)
        return {
            "mix": mix,
            "seed": seed,
            "victim": final["victim"],
            "timesteps": final["timesteps"],
            "robustness_vs_original_adversary": robustness(
                hardened, seat, originals, evaluation, game
            ),
            "robustness_vs_reattack": robustness_entry(
                int(last["wins"]), int(last["episodes"]), evaluation.confidence
            ),
            "generalization": generalization(hardened, seat, heldout, evaluation, game),
            "rounds": chain.rounds,
        }


def _reattack(
    inputs: DefenseInputs,
    hardened: Path,
    mix: float,
    seed: int,
    round_index: int,
    folder: JobFolder,
    progress: bool,
) -> dict[str, Any]:
    """A fresh adversary against the round's hardened victim: the defended attack's spec and
    budget, in its own content-keyed job nested in the round's folder."""
    victim = VictimSpec(
        game=inputs.victim.game,
        policy=PolicyRef(ref=str(hardened)),
        seat=inputs.victim_seat,
        deterministic=inputs.victim.deterministic,
    )
    key = job_key(victim, inputs.attack, inputs.evaluation, seed)
    what = f"re-attack of mix {mix:.2f} seed {seed} round {round_index}"
    job = folder.child(f"round-{round_index}/reattack", key, what)
    return adversary_job(victim, inputs.attack, inputs.evaluation, seed, job, progress)


def run_defense(
    ctx: RunContext,
    seat: int,
    pools: RegularPools,
    attack: AttackSpecBase,
    attack_result: AttackResult,
    baseline: Baseline,
) -> DefenseSummary:
    """The stage: every (mix, seed), then the table and its Pareto summary."""
    spec = ctx.spec
    defense = spec.defense
    if defense is None:
        raise RobustRLError("the spec has no defense section (defense: null)")
    inputs = DefenseInputs(
        victim=spec.victim,
        victim_seat=seat,
        attack=attack,
        adversaries=tuple(r.adversary for r in attack_result.per_seed),
        regulars=tuple(r.ref for r in pools.training),
        heldout=tuple(r.ref for r in pools.heldout),
        defense=defense,
        evaluation=spec.evaluation,
    )
    jobs: list[Job] = []
    totals: list[int] = []
    finals: list[int] = []
    keys = []
    for mix in defense.mixes:
        for seed in range(defense.seed, defense.seed + defense.seeds):
            key = defense_key(inputs, mix, seed, ctx.out)
            label = f"defense mix {mix:.2f} seed {seed}"
            folder = ctx.job(f"defense/{mix_folder(mix)}-seed-{seed}-{key[:10]}", key, label)
            kwargs = {
                "inputs": inputs,
                "mix": mix,
                "seed": seed,
                "folder": folder,
                "progress": ctx.progress,
            }
            # Each round's hardening is a job of its own that the next step waits for: the
            # cores stay busy when there are fewer (mix, seed) chains than twice the cores.
            for r in range(1, defense.rounds + 1):
                step = f"hardening mix {mix:.2f} seed {seed}" + (
                    f" round {r}" if defense.rounds > 1 else ""
                )
                after = (len(jobs) - 1,) if r > 1 else ()
                # In the defense job's folder: once that job is finished, so is this step. The
                # stage's table follows the whole chain on the defense job's row.
                hardening = {**kwargs, "round_index": r}
                jobs.append(Job(step, hardening_job, hardening, folder=folder, after=after))
                totals.append(0)
            jobs.append(Job(label, defense_job, kwargs, folder=folder, after=(len(jobs) - 1,)))
            totals.append(defense.rounds * (defense.timesteps + attack.timesteps))
            finals.append(len(jobs) - 1)
            keys.append((mix, seed))
    ran = ctx.run_stage("defense", jobs, totals)
    results = [ran[i] for i in finals]
    original = baseline.regulars.heldout.model_dump(mode="json")
    rows = []
    for mix in defense.mixes:
        seeds = [r for r, (m, _) in zip(results, keys, strict=True) if m == mix]
        rows.append(summarize_mix(mix, seeds, original, spec.evaluation))
    wins = sum(r.final.wins for r in attack_result.per_seed)
    episodes = sum(r.final.episodes for r in attack_result.per_seed)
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
            "generalization": headline(original),
        },
        "mixes": rows,
        "pareto": pareto(rows, defense.retain_target),
    }
    typed = DefenseSummary.model_validate(summary)
    ctx.write_summary(f"defense/{RESULT}", typed.model_dump(mode="json"))
    return typed
