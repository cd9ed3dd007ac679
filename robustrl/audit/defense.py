"""Stage ``defense``: every (mix, seed) hardened, re-attacked and measured; then the table.

One job per (mix, seed), in a folder keyed by the content of its inputs
(``defense/mix-0.50-seed-S-KEY``), that runs the defense method's rounds
(:mod:`robustrl.audit.defense_rounds`, the method's object from :mod:`robustrl.defenses.registry`).
The rounds live in a folder of their own, keyed like the job but without the number of rounds
(:func:`chain_key`), so that a spec given more rounds reuses the rounds already run:

    defense/mix-M-seed-S-KEY/
      result.json               the defense job: the final victim measured
    defense/chains/mix-M-seed-S-CHAIN/
      round-R/                  the round's hardening job (the method's plan, the victim, the
        victim.safetensors      method's review: population's guard, PSRO's meta-game)
        reattack[-seed-X]/      one content-keyed re-attack per seed of the round

The stage schedules each round's hardening and each of its re-attacks as jobs of their own
(:func:`hardening_job`, then the round's re-attacks side by side, :func:`reattack_job`), all
nested in the chain's folder and reused on ``--resume``, so that a few (mix, seed)
chains on two cores do not leave a core idle; every step seeds itself, so the split changes
no number. The defense job (:func:`defense_job`) then measures the final victim: robustness
against the original adversaries and against its re-attacks, and generalization against the
held-out regular agents that no defense saw. The stage summarizes each mix across seeds and
names the Pareto frontier and the recommended mix, with the exploitability of every mix (the
re-attacks' timesteps to the threshold and final win rate, per round and for the final victim).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from robustrl.audit.context import RunContext
from robustrl.audit.defense_rounds import defend, reattack, run_chain
from robustrl.audit.executors import Job
from robustrl.audit.jobs import (
    RESULT,
    JobFolder,
    content_key,
    policy_identity,
    run_job,
    victim_identity,
)
from robustrl.defenses.hardening import DefenseInputs, mix_folder
from robustrl.defenses.pools import RegularPools
from robustrl.defenses.registry import defense_for
from robustrl.defenses.summary import (
    attach_exploitability,
    original_exploitability,
    pareto,
    summarize_mix,
)
from robustrl.errors import RobustRLError
from robustrl.evaluation.measures import headline, robustness_entry
from robustrl.results import (
    AttackResult,
    Baseline,
    DefenseJobResult,
    DefenseSummary,
    ReattackRecord,
)
from robustrl.specs import AttackSpecBase
from robustrl.storage import inside, notice, sha256_file

#: Where the rounds of every (mix, seed) live, apart from the defense jobs that use them.
CHAINS = "defense/chains"


def defense_key(inputs: DefenseInputs, mix: float, seed: int, root: Path) -> str:
    """Content hash of one (mix, seed) job (policies by the bytes of their files); the
    population fields count only for the population methods (:meth:`DefenseSpec.key_fields`)."""
    return content_key(_key_fields(inputs, mix, seed, root, inputs.defense.key_fields()))


def chain_key(inputs: DefenseInputs, mix: float, seed: int, root: Path) -> str:
    """Content hash of one (mix, seed)'s rounds: the defense job's without the number of rounds
    (:meth:`DefenseSpec.round_fields`). A spec given more rounds (``--resume``) reuses the
    rounds it ran and runs only the new ones."""
    return content_key(
        {"chain": _key_fields(inputs, mix, seed, root, inputs.defense.round_fields())}
    )


def _folder_name(mix: float, seed: int, key: str) -> str:
    """``mix-M-seed-S-KEY``: a (mix, seed)'s folder, its job key's first 10 digits."""
    return f"{mix_folder(mix)}-seed-{seed}-{key[:10]}"


def chain_folder(inputs: DefenseInputs, mix: float, seed: int, root: Path) -> JobFolder:
    """The folder that holds one (mix, seed)'s rounds (``defense/chains/mix-M-seed-S-KEY``)."""
    key = chain_key(inputs, mix, seed, root)
    rel = f"{CHAINS}/{_folder_name(mix, seed, key)}"
    return JobFolder(root, rel, key, f"the rounds of mix {mix:.2f} seed {seed}")


def _key_fields(
    inputs: DefenseInputs, mix: float, seed: int, root: Path, defense: dict[str, Any]
) -> dict[str, Any]:
    """The key's content, with the defense spec's fields ``defense`` (less what varies per
    job: the mixes and seeds, which the key holds as ``mix`` and ``seed``)."""
    defense = dict(defense)
    for varying in ("mixes", "seeds", "seed"):
        defense.pop(varying, None)
    return {
        "victim": victim_identity(inputs.victim),
        "seat": inputs.victim_seat,
        "attack": inputs.attack.digest(),
        "adversaries": [sha256_file(inside(root, p)) for p in inputs.adversaries],
        "regulars": [policy_identity(r) for r in inputs.regulars],
        "heldout": [policy_identity(r) for r in inputs.heldout],
        # by the bytes of their files, like the pools; absent without them (earlier keys)
        **(
            {"guard": [policy_identity(r) for r in inputs.guard_regulars]}
            if inputs.guard_regulars
            else {}
        ),
        "defense": defense,
        "evaluation": inputs.evaluation.digest(),
        "mix": mix,
        "seed": seed,
    }


def defense_job(
    inputs: DefenseInputs,
    mix: float,
    seed: int,
    folder: JobFolder,
    chain: JobFolder,
    progress: bool = True,
) -> dict[str, Any]:
    """Harden, re-attack and measure one (mix, seed); reused when finished and verified.

    Every round's hardening and re-attack is a job of its own nested in ``chain``, so the
    stage may run them ahead as separate jobs and this one reuses them.
    """
    method = defense_for(inputs.defense)

    def compute() -> dict[str, Any]:
        measured = defend(method, inputs, mix, seed, chain, progress)
        return DefenseJobResult.model_validate(measured).model_dump(mode="json")

    return run_job(folder, compute)


def hardening_job(
    inputs: DefenseInputs,
    mix: float,
    seed: int,
    chain: JobFolder,
    round_index: int,
    progress: bool = True,
) -> dict[str, Any] | None:
    """The rounds of one (mix, seed) up to round ``round_index``'s hardened (and reviewed)
    victim, earlier rounds reused: a step the stage runs ahead of :func:`defense_job`; None
    when an earlier round was rolled back."""
    started = time.time()
    ran = run_chain(
        defense_for(inputs.defense), inputs, mix, seed, chain, progress, through=round_index
    )
    if len(ran.attempted) < round_index:
        return None
    hardened = ran.attempted[-1]
    _say_if_reused(
        chain, hardened.victim, f"hardening mix {mix:.2f} seed {seed} round {round_index}", started
    )
    return hardened.model_dump(mode="json")


def reattack_job(
    inputs: DefenseInputs,
    mix: float,
    seed: int,
    chain: JobFolder,
    round_index: int,
    j: int,
    progress: bool = True,
) -> dict[str, Any] | None:
    """The ``j``-th re-attack of round ``round_index`` (the rounds up to its hardening
    reused), a step the stage runs beside the round's other re-attacks; None when the round
    (or an earlier one) was rolled back."""
    method = defense_for(inputs.defense)
    ran = run_chain(method, inputs, mix, seed, chain, progress, through=round_index)
    if ran.stopped or len(ran.kept) < round_index:
        return None
    target = chain.resolve(ran.kept[-1].shipped)
    attack_seed = method.reattack_seeds(seed, round_index)[j]
    started = time.time()
    record = reattack(inputs, target, mix, seed, round_index, chain, progress, attack_seed)
    what = f"re-attack mix {mix:.2f} seed {seed} round {round_index}"
    _say_if_reused(chain, record.adversary, what, started)
    return record.model_dump(mode="json")


def _say_if_reused(chain: JobFolder, artifact: str, what: str, started: float) -> None:
    """Say so when a step found its work already in the rounds' folder (a resumed run, or a
    spec given more rounds than the run that made them): its round's result predates the
    step, which then only verified it (the stage logs it as done in about 0 s)."""
    result = chain.resolve(artifact).parent / RESULT
    if result.is_file() and result.stat().st_mtime < started:
        notice(f"reuse {what} (in the rounds' folder: finished earlier, verified)")


def _steps(
    kwargs: dict[str, Any], mix: float, seed: int, folder: JobFolder, first: int
) -> tuple[list[Job], tuple[int, ...]]:
    """The steps of one (mix, seed), run ahead of its defense job: each round's hardening
    (after the previous round's re-attacks), then that round's re-attacks side by side (each
    after the hardening). ``first``: the index of the first step in the stage's job list.
    Returns the steps and the indices of the last round's re-attacks, which the defense job
    waits for. The steps run in the rounds' folder (``kwargs["chain"]``); ``folder``, the
    defense job's, is where the stage sees them finished (reused once that job is)."""
    inputs: DefenseInputs = kwargs["inputs"]
    kwargs = {k: v for k, v in kwargs.items() if k != "folder"}
    method = defense_for(inputs.defense)
    rounds = inputs.defense.rounds
    steps: list[Job] = []
    waiting: tuple[int, ...] = ()
    for r in range(1, rounds + 1):
        name = f"mix {mix:.2f} seed {seed}" + (f" round {r}" if rounds > 1 else "")
        hardening = Job(
            f"hardening {name}",
            hardening_job,
            {**kwargs, "round_index": r},
            folder=folder,
            after=waiting,
        )
        steps.append(hardening)
        index = first + len(steps) - 1
        waiting = ()
        for j, attack_seed in enumerate(method.reattack_seeds(seed, r)):
            what = f"re-attack {name}" + (
                f" attack seed {attack_seed}" if attack_seed is not None else ""
            )
            steps.append(
                Job(
                    what,
                    reattack_job,
                    {**kwargs, "round_index": r, "j": j},
                    folder=folder,
                    after=(index,),
                )
            )
            waiting += (first + len(steps) - 1,)
    return steps, waiting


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
    method = defense_for(defense)
    inputs = DefenseInputs(
        victim=spec.victim,
        victim_seat=seat,
        # A stealth attack's monitor was fitted on the original victim's features: re-attacks of
        # a hardened victim train on the game reward (the key is the plain attack's).
        attack=attack.model_copy(update={"detection_penalty": None}),
        adversaries=tuple(r.adversary for r in attack_result.per_seed),
        regulars=tuple(r.ref for r in pools.training),
        heldout=tuple(r.ref for r in pools.heldout),
        defense=defense,
        evaluation=spec.evaluation,
        # The baseline measured the original against the training regulars; the guard's own
        # players (guard_regulars) are measured by the job.
        held_in_original=(
            None
            if baseline.regulars.training is None or defense.guard_regulars is not None
            else baseline.regulars.training.value
        ),
        guard_regulars=tuple(r.ref for r in defense.guard_regulars or []),
        original_reattacks=tuple(
            ReattackRecord(
                adversary=r.adversary,
                final=r.final,
                timesteps_to_threshold=r.timesteps_to_threshold,
                curve=r.curve,
                seed=r.seed,
            )
            for r in attack_result.per_seed
        ),
    )
    jobs: list[Job] = []
    totals: list[int] = []
    finals: list[int] = []
    keys = []
    for mix in defense.mixes:
        for seed in range(defense.seed, defense.seed + defense.seeds):
            key = defense_key(inputs, mix, seed, ctx.out)
            label = f"defense mix {mix:.2f} seed {seed}"
            chain = chain_folder(inputs, mix, seed, ctx.out)
            # The job's result relies on its rounds (and only those of a longer spec's chain).
            uses = tuple(f"{chain.rel}/round-{r}" for r in range(1, defense.rounds + 1))
            rel = f"defense/{_folder_name(mix, seed, key)}"
            folder = ctx.job(rel, key, label, uses)
            kwargs = {
                "inputs": inputs,
                "mix": mix,
                "seed": seed,
                "folder": folder,
                "chain": chain,
                "progress": ctx.progress,
            }
            steps, last = _steps(kwargs, mix, seed, folder, len(jobs))
            jobs += steps
            # The stage's table follows the whole chain on the defense job's row.
            totals += [0] * len(steps)
            job = Job(
                label, defense_job, kwargs, folder=folder, after=last, watch=chain.path,
                model=DefenseJobResult,
            )  # fmt: skip
            jobs.append(job)
            totals.append(method.total(attack.timesteps))
            finals.append(len(jobs) - 1)
            keys.append((mix, seed))
    ran = ctx.run_stage("defense", jobs, totals)
    results = [ran[i] for i in finals]
    heldout = baseline.regulars.heldout
    assert heldout is not None  # check_pools refuses a defense without held-out regulars
    original = heldout.model_dump(mode="json")
    rows = []
    for mix in defense.mixes:
        seeds = [r for r, (m, _) in zip(results, keys, strict=True) if m == mix]
        rows.append(summarize_mix(mix, seeds, original, spec.evaluation))
    rows = attach_exploitability(rows, results, attack, spec.evaluation)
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
            "exploitability": original_exploitability(attack_result, spec.evaluation),
        },
        "mixes": rows,
        "pareto": pareto(rows, defense.retain_target),
        "population": method.settings(),
    }
    typed = DefenseSummary.model_validate(summary)
    ctx.write_summary(f"defense/{RESULT}", typed.model_dump(mode="json"))
    return typed
