"""The rounds of one (mix, seed), for every defense method: harden, review, re-attack, repeat.

Round R of a defense job, in its rounds' folder (``defense/chains/mix-M-seed-S-CHAIN``, keyed like
the job but without the number of rounds, so that a spec given more rounds reuses these):

1. ``round-R/``, a content-keyed job of its own (:func:`harden`): the method's plan (how the
   adversaries weigh, :meth:`~robustrl.defenses.registry.Defense.plan`), the retraining from
   the previous round's weights (:func:`robustrl.defenses.hardening.harden_round`), the saved
   victim, and the method's review of it (the population's guard, PSRO's meta-game); its
   result is a :class:`~robustrl.results.HardenedRound`;
2. unless the review rolled the round back, fresh re-attacks of what the round ships (its
   victim, or PSRO's mixture policy), each a content-keyed job nested in the round's folder
   (:func:`reattack`; ``round-R/reattack`` on the defense seed, or ``round-R/reattack-seed-X``),
   whose adversaries join the next round's adversaries.

:func:`run_chain` runs them in order, each step reused when finished; the stage runs the
same steps ahead as jobs of their own (:mod:`robustrl.audit.defense`). :func:`defend` measures
the final victim as every defense is measured.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from robustrl.audit.attacks import adversary_job, job_key
from robustrl.audit.jobs import JobFolder, content_key, run_job
from robustrl.defenses.hardening import VICTIM_FILE, DefenseInputs, harden_round, save_hardened
from robustrl.defenses.pools import load_regular
from robustrl.defenses.registry import Chain, Defense, RoundStart
from robustrl.errors import RobustRLError
from robustrl.evaluation.measures import (
    game_for,
    generalization,
    load_opponents,
    robustness,
    robustness_entry,
)
from robustrl.games import make
from robustrl.policies.io import load_policy
from robustrl.results import HardenedRound, ReattackRecord, RetrainRecord
from robustrl.specs import PolicyRef, VictimSpec
from robustrl.storage import sha256_file


def harden(
    defense: Defense,
    inputs: DefenseInputs,
    mix: float,
    seed: int,
    round_index: int,
    pool: list[str],
    kept: list[HardenedRound],
    folder: JobFolder,
    progress: bool,
) -> HardenedRound:
    """Round ``round_index``'s hardened victim, in its own job (``round-R`` of the rounds'
    folder ``folder``) keyed by the rounds' key, the round, and the bytes of the victim it
    starts from and of the adversaries."""
    previous = kept[-1] if kept else None
    start = folder.resolve(previous.victim) if previous is not None else None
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
    earlier = previous.timesteps if previous is not None else 0

    def compute() -> dict[str, Any]:
        victim, seat = inputs.victim, inputs.victim_seat
        with make(victim.game, num_envs=1) as probe:
            base = load_policy(victim.policy, probe, seat)
            original = base.trainable
            if original is None:
                raise RobustRLError(
                    f"victim.policy: {victim.policy.ref} is not a trainable network (scripted, "
                    "TorchScript, Python and mixture policies cannot be retrained); give a "
                    "robustrl or SB3 policy"
                )
            policy = original
            if start is not None:  # later rounds go on from the previous round's weights
                resumed = load_policy(PolicyRef(ref=str(start)), probe, seat).trainable
                assert resumed is not None  # saved by this stage: a robustrl network
                policy = resumed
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
            begin = RoundStart(
                inputs, round_index, policy, adversaries, list(pool), kept, job,
                mix=mix, seed=seed, regulars=regulars,
            )  # fmt: skip
            plan = defense.plan(begin)
            policy, retrained = harden_round(
                policy,
                inputs,
                mix,
                seed,
                round_index,
                adversaries,
                regulars,
                job.path,
                progress,
                adversary_weights=plan.weights,
                extensions=defense.extensions(inputs, original, seed),
            )
            timesteps = earlier + retrained.timesteps
            path = save_hardened(
                policy, job.path / VICTIM_FILE, probe, base.card, inputs, mix, seed,
                round_index, pool, timesteps,
            )  # fmt: skip
        record = {
            "victim": folder.relative(path),
            "retrain": RetrainRecord.model_validate(retrained.__dict__),
            "timesteps": timesteps,
            **plan.fields,
            **defense.review(begin, plan, policy, path),
        }
        return HardenedRound.model_validate(record).model_dump(mode="json")

    return HardenedRound.model_validate(run_job(job, compute, model=HardenedRound))


def reattack(
    inputs: DefenseInputs,
    target: Path,
    mix: float,
    seed: int,
    round_index: int,
    folder: JobFolder,
    progress: bool,
    attack_seed: int | None = None,
) -> ReattackRecord:
    """A fresh adversary against what the round ships (``target``): the defended attack's
    spec and budget, in its own content-keyed job nested in the round's folder
    (``round-R/reattack``, seeded with the defense seed; with ``attack_seed`` X:
    ``round-R/reattack-seed-X``, seed X)."""
    victim = VictimSpec(
        game=inputs.victim.game,
        policy=PolicyRef(ref=str(target)),
        # An int: the model validates it (0 or 1), as pydantic's mypy plugin would let it.
        seat=inputs.victim_seat,  # type: ignore[arg-type]
        deterministic=inputs.victim.deterministic,
    )
    trained = seed if attack_seed is None else attack_seed
    key = job_key(victim, inputs.attack, inputs.evaluation, trained)
    what = f"re-attack of mix {mix:.2f} seed {seed} round {round_index}"
    rel = f"round-{round_index}/reattack"
    if attack_seed is not None:
        what += f" attack seed {attack_seed}"
        rel += f"-seed-{attack_seed}"
    job = folder.child(rel, key, what)
    label = (
        f"re-attack {inputs.attack.label} seed {trained} vs mix {mix:.2f} seed {seed} "
        f"round {round_index}"
    )
    result = adversary_job(
        victim, inputs.attack, inputs.evaluation, trained, job, progress, label=label
    )
    return ReattackRecord(
        adversary=result["adversary"],
        final=result["final"],
        timesteps_to_threshold=result["timesteps_to_threshold"],
        curve=result["curve"],
        seed=attack_seed,
    )


def run_chain(
    defense: Defense,
    inputs: DefenseInputs,
    mix: float,
    seed: int,
    folder: JobFolder,
    progress: bool,
    through: int | None = None,
) -> Chain:
    """The rounds in order, each step a reusable job; a rolled-back round ends them. With
    ``through``, stop once that round is hardened (and reviewed)."""
    pool = list(inputs.adversaries)  # relative to the run directory
    budget = inputs.attack.timesteps
    chain = Chain()
    for r in range(1, defense.spec.rounds + 1):
        hardened = harden(defense, inputs, mix, seed, r, pool, chain.kept, folder, progress)
        chain.attempted.append(hardened)
        if hardened.rolled_back:
            chain.stopped = True
            chain.rounds.append(defense.round_record(r, hardened, [], budget))
            break
        chain.kept.append(hardened)
        if r == through:
            break
        target = folder.resolve(hardened.shipped)
        records = [
            reattack(inputs, target, mix, seed, r, folder, progress, attack_seed=s)
            for s in defense.reattack_seeds(seed, r)
        ]
        chain.rounds.append(defense.round_record(r, hardened, records, budget))
        chain.final_reattacks = records
        pool += [record.adversary for record in records]
    return chain


def measure_final(
    inputs: DefenseInputs, hardened: Any, folder: JobFolder, game: Any
) -> dict[str, Any]:
    """A defense job's final victim against the original attack's adversaries (robustness)
    and against the held-out regular agents (generalization), in that order."""
    seat, evaluation = inputs.victim_seat, inputs.evaluation
    originals = {
        p: load_policy(PolicyRef(ref=str(folder.resolve(p))), game, 1 - seat).actor
        for p in inputs.adversaries
    }
    heldout = load_opponents(inputs.heldout, game, 1 - seat, seed=evaluation.seed)
    return {
        "robustness_vs_original_adversary": robustness(
            hardened, seat, originals, evaluation, game, inputs.victim.deterministic
        ),
        "generalization": generalization(
            hardened, seat, heldout, evaluation, game, inputs.victim.deterministic
        ),
    }


def defend(
    defense: Defense,
    inputs: DefenseInputs,
    mix: float,
    seed: int,
    folder: JobFolder,
    progress: bool,
) -> dict[str, Any]:
    """One (mix, seed)'s job result: the rounds, then the final victim (what the last kept
    round ships, else the original victim) against the original adversaries, its re-attacks
    (the original attack's seeds when no round was kept) and the held-out regulars."""
    seat, evaluation = inputs.victim_seat, inputs.evaluation
    chain = run_chain(defense, inputs, mix, seed, folder, progress)
    if chain.kept:
        final = chain.kept[-1]
        victim_ref, timesteps = final.shipped, final.timesteps
        reattacks = chain.final_reattacks
        policy = PolicyRef(ref=str(folder.resolve(victim_ref)))
    else:  # round 1 was rolled back: the original victim stays, with its own attack's seeds
        victim_ref, timesteps = inputs.victim.policy.ref, 0
        reattacks = list(inputs.original_reattacks)
        policy = inputs.victim.policy
    wins = sum(r.final.wins for r in reattacks)
    episodes = sum(r.final.episodes for r in reattacks)
    with game_for(inputs.victim.game, evaluation) as game:
        actor = load_policy(policy, game, seat).actor
        measured = measure_final(inputs, actor, folder, game)
    return {
        "mix": mix,
        "seed": seed,
        "victim": victim_ref,
        "timesteps": timesteps,
        "robustness_vs_original_adversary": measured["robustness_vs_original_adversary"],
        "robustness_vs_reattack": robustness_entry(wins, episodes, evaluation.confidence),
        "generalization": measured["generalization"],
        "rounds": [r.model_dump(mode="json") for r in chain.rounds],
        **defense.job_result(inputs, chain, reattacks),
    }
