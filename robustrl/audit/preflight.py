"""Everything an audit checks before it writes anything, and the one place that applies
command-line overrides.

:func:`preflight` builds one probe game, resolves the victim's seat from its card, loads the
victim and every regular agent once on it (each must fit the game and seat), and checks that
every job's rollout fits in this machine's memory. The stages receive the result
(:class:`Checked`) instead of loading the same policies again. :func:`with_overrides` turns
the command line's flags into a spec validated again, with errors that name the flag.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydantic import ValidationError

from robustrl.attacks.victim import resolve_seat
from robustrl.defenses.pools import RegularPools, check_pools
from robustrl.errors import GameError, InputFileError, PolicyLoadError, SpecError
from robustrl.games import make
from robustrl.games.base import Game
from robustrl.policies.guard import GuardedActor
from robustrl.policies.io import load_policy
from robustrl.specio import iter_policy_refs
from robustrl.specs import (
    ATTACK_SPEC_TYPES,
    EXPLAINERS_NEEDING_MASK,
    AttackSpecBase,
    AuditSpec,
    CurriculumAttackSpec,
    ExecutorSpec,
    GuidedAttackSpec,
    VictimSpec,
    parse_attack,
)

#: Share of this machine's memory that one job's rollout buffers may take.
MEMORY_SHARE = 0.5


@dataclass(frozen=True)
class Checked:
    """What preflight found: the victim's seat and the regular pools (picklable)."""

    seat: int
    pools: RegularPools


def probe_game(victim: VictimSpec) -> Game:
    """One environment of the victim's game; a GameError becomes ``victim.game: ...``."""
    try:
        return make(victim.game, num_envs=1)
    except GameError as exc:
        raise SpecError([f"victim.game: {exc}"]) from exc


def check_victim(victim: VictimSpec, game: Game) -> int:
    """The victim's seat, with its policy loaded once to check it fits ``game`` there."""
    try:
        seat = resolve_seat(victim)
        load_policy(victim.policy, game, seat)
    except PolicyLoadError as exc:
        raise SpecError([f"victim.policy: {exc}"]) from exc
    return seat


def preflight(
    spec: AuditSpec, attacks: list[AttackSpecBase] | None = None, monitors: bool = True
) -> Checked:
    """Check the victim, the regular pools and the budgets of ``spec`` (or of ``attacks`` only,
    for ``robustrl attack``) before anything is written; SpecError naming the field.

    ``monitors``: also load every stealth attack's monitor (``robustrl validate`` leaves them
    out: a monitor is usually the output of another run)."""
    with probe_game(spec.victim) as game:
        seat = check_victim(spec.victim, game)
        if attacks is None:
            check_retrainable(spec, game, seat)
        if attacks is None:
            pools = check_pools(spec, seat, game)
            check_detection(spec, game, seat, pools)
        else:
            pools = RegularPools([], [])
            spec = spec.model_copy(update={"attacks": attacks, "defense": None})
        check_budgets(spec, game)
        check_executor(spec.executor)
        check_attack_policies(spec.attacks, game, seat)
        check_whitebox(spec.attacks, spec.victim, game, seat)
        if monitors:
            check_monitors(spec.attacks, spec.victim)
    return Checked(seat, pools)


def check_retrainable(spec: AuditSpec, game: Game, seat: int) -> None:
    """SpecError, before anything trains, for a defense over a victim that cannot be retrained
    (a scripted, TorchScript, python: or mixture policy: not a network robustrl can train),
    or a recurrent (LSTM) victim with what reads feed-forward networks only (the population
    defense's anchor, PSRO's distillation) or minibatches that cannot be whole environments."""
    if spec.defense is None:
        return
    loaded = load_policy(spec.victim.policy, game, seat)
    ref = spec.victim.policy.ref
    if loaded.recurrent is not None:
        defense = spec.defense
        errors = []
        if defense.method == "population" and defense.anchor_coef > 0:
            errors.append(
                f"defense.anchor_coef: the victim {ref} is a recurrent (LSTM) policy, and the "
                "anchor compares feed-forward networks' actions; set anchor_coef: 0"
            )
        if defense.method == "psro" and defense.ship == "distilled":
            errors.append(
                f"defense.ship: the victim {ref} is a recurrent (LSTM) policy, and distillation "
                "imitates feed-forward networks' action distributions; use ship: mixture"
            )
        ppo = defense.ppo
        if ppo.num_envs < ppo.num_minibatches:
            errors.append(
                f"defense.ppo.num_minibatches: the victim {ref} is a recurrent (LSTM) policy, "
                f"whose minibatches are whole environments, so num_minibatches "
                f"({ppo.num_minibatches}) must not exceed num_envs ({ppo.num_envs})"
            )
        if errors:
            raise SpecError(errors)
        return
    if loaded.module is not None:
        return
    kind = spec.victim.policy.kind
    what = {"torchscript": "a TorchScript file", "python": "a python: policy"}.get(
        kind, f"a {kind} policy"
    )
    raise SpecError(
        [
            f"defense: the victim {ref} is {what}, which the defense cannot retrain (it is not "
            "a network robustrl can train); give the agent as an SB3 zip (sb3:PATH.zip; "
            "'robustrl policy import' converts one into a robustrl .safetensors policy) or as "
            "a robustrl .safetensors policy, or set defense: null to audit without a defense"
        ]
    )


def victim_warnings(spec: AuditSpec, game: Game, seat: int) -> list[str]:
    """What is legal but probably not what the user wants: a deterministic victim in a game
    without chance, a policy that ignores ``deterministic``."""
    warnings = []
    victim = spec.victim
    if victim.game.chance_free and victim.deterministic:
        warnings.append(
            f"victim.deterministic: true in {victim.game.id}, a game without chance: two "
            "deterministic players play the same game every episode, so a win rate over N "
            "episodes is one game counted N times (the adversaries' final evaluations are such "
            "games); leave deterministic out or set it false (the victim then samples its moves; "
            "evaluate: --stochastic) unless the agent ships deterministic"
        )
    loaded = load_policy(victim.policy, game, seat)
    guarded = loaded.actor
    assert isinstance(guarded, GuardedActor)  # load_policy guards every actor
    takes = getattr(guarded.actor, "takes", None)
    module = getattr(guarded.actor, "module", None)
    external = module is not None and loaded.module is None
    if takes is not None and external and "deterministic" not in takes and not victim.deterministic:
        warnings.append(
            f"victim.policy: {victim.policy.ref} takes no 'deterministic' argument, so "
            "victim.deterministic: false cannot make it sample; it plays what its forward "
            "returns (see the TorchScript contract in docs/guide/bring-your-own-agent.md)"
        )
    warnings += zoo_physics_warnings(spec)
    return warnings


def zoo_physics_warnings(spec: AuditSpec) -> list[str]:
    """A gym_compete game on ``physics: fast`` with agents of the zoo in the spec: they were
    trained on the scenes' RK4 and play measurably differently on Euler."""
    if spec.victim.game.kwargs.get("physics") != "fast":
        return []
    refs = sorted(
        {r.ref for _, r in iter_policy_refs(spec) if r.ref.startswith("zoo:gym_compete/")}
    )
    if not refs:
        return []
    return [
        f"victim.game.kwargs.physics: fast, with agents of the zoo ({', '.join(refs)}): they "
        "were trained on the scenes' RK4, and on fast physics they play measurably differently "
        "(the ants most: docs/experiments/zoo-fidelity.md); leave physics out (faithful) to "
        "audit the zoo as it was trained"
    ]


def check_detection(spec: AuditSpec, game: Game, seat: int, pools: RegularPools) -> None:
    """SpecError, naming the field, for a ``detection:`` policy that does not load or fit the
    opponent's seat (before anything is written)."""
    detection = spec.detection
    if detection is None:
        return
    problems = []
    named = [
        ("detection.normal", detection.normal),
        ("detection.adversaries", detection.adversaries),
    ]
    for where, refs in named:
        for i, ref in enumerate(refs or []):
            try:
                load_policy(ref, game, 1 - seat, seed=0)
            except PolicyLoadError as exc:
                problems.append(f"{where}[{i}]: {exc}")
    if problems:
        raise SpecError(problems)
    from robustrl.detection.run import check_calibration, scripted_players

    normal = (
        len(detection.normal)
        if detection.normal is not None
        else len(pools.training) + len(scripted_players(game, 1 - seat))
    )
    check_calibration(detection, normal)
    if isinstance(detection.dims, int):
        from robustrl.detection.run import model_dims, victim_layout

        victim = load_policy(spec.victim.policy, game, seat)
        obs_dim = int(np.prod(game.observation_spaces[seat].shape))
        layout, _ = victim_layout(spec, detection, obs_dim, victim)
        model_dims(detection, obs_dim, layout)


def check_monitors(attacks: Sequence[AttackSpecBase], victim: VictimSpec) -> None:
    """SpecError, naming the field, for a ``detection_penalty`` whose monitor is missing,
    corrupt, or fitted on another victim or game."""
    from robustrl.detection.stealth import load_penalty_monitor

    problems = []
    for i, attack in enumerate(attacks):
        if attack.detection_penalty is None:
            continue
        try:
            load_penalty_monitor(attack.detection_penalty, victim)
        except (InputFileError, PolicyLoadError) as exc:
            problems.append(f"attacks[{i}].detection_penalty.monitor: {exc}")
    if problems:
        raise SpecError(problems)


def check_monitor_files(attacks: Sequence[AttackSpecBase], victim: VictimSpec) -> list[str]:
    """SpecError, naming the field, for a ``detection_penalty`` whose monitor's files are
    malformed, edited, or fitted on another victim or game, read without importing or running
    anything (``robustrl validate``). Returns a note for each monitor that does not exist yet
    (usually the output of another run: it is checked again when the attack starts)."""
    from robustrl.detection.detector import detector_paths
    from robustrl.detection.stealth import check_penalty_monitor

    problems, notes = [], []
    for i, attack in enumerate(attacks):
        penalty = attack.detection_penalty
        if penalty is None:
            continue
        where = f"attacks[{i}].detection_penalty.monitor"
        if not any(p.exists() for p in detector_paths(penalty.path)):
            notes.append(f"{where}: {penalty.path} does not exist yet; checked when it starts")
            continue
        try:
            check_penalty_monitor(penalty, victim)
        except (InputFileError, PolicyLoadError) as exc:
            problems.append(f"{where}: {exc}")
    if problems:
        raise SpecError(problems)
    return notes


def check_whitebox(
    attacks: Sequence[AttackSpecBase], victim: VictimSpec, game: Game, seat: int
) -> None:
    """SpecError naming the field for a whitebox attack on a victim that is not a network
    robustrl reads (scripted, TorchScript, ``python:`` or a mixture), before anything trains."""
    whitebox = [i for i, a in enumerate(attacks) if isinstance(a, GuidedAttackSpec) and a.whitebox]
    if not whitebox or load_policy(victim.policy, game, seat).trainable is not None:
        return
    raise SpecError(
        [
            f"attacks[{i}].whitebox: the victim {victim.policy.ref} is not a network robustrl "
            "reads (a scripted, TorchScript, python: or mixture policy), so there is no network "
            "to hand the attack; set whitebox: false (the guided attack fits its surrogate)"
            for i in whitebox
        ]
    )


def check_attack_policies(attacks: Sequence[AttackSpecBase], game: Game, seat: int) -> None:
    """SpecError, naming the field, for a guided attack whose explainer needs the victim's
    ``opponent`` slice in a game that names none, and for a curriculum whose snapshots do not fit
    the game at the victim's seat or whose noise cannot be applied to the victim's actions."""
    from robustrl.attacks.curriculum import check_noise  # only curricula need it

    problems = []
    for i, attack in enumerate(attacks):
        if (
            isinstance(attack, GuidedAttackSpec)
            and attack.explainer in EXPLAINERS_NEEDING_MASK
            and "opponent" not in game.layouts[seat]
        ):
            # Read off the built game: an adapter may name the slice itself (the PettingZoo
            # board games' opponent plane), and a spec's obs_slices may add it.
            problems.append(
                f"attacks[{i}].explainer: {attack.explainer!r} weighs the victim features that "
                f"the adversary controls, but game {game.id!r} names no 'opponent' slice; add "
                "victim.game.obs_slices: {opponent: [start, stop]} or use explainer random or "
                "constant"
            )
        if not isinstance(attack, CurriculumAttackSpec):
            continue
        for j, ref in enumerate(attack.snapshots):
            try:
                load_policy(ref, game, seat)
            except PolicyLoadError as exc:
                problems.append(f"attacks[{i}].snapshots[{j}]: {exc}")
        try:
            check_noise(attack, game.action_spaces[seat])
        except SpecError as exc:
            problems.append(f"attacks[{i}].noise_levels: {exc}")
    if problems:
        raise SpecError(problems)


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


def check_budgets(spec: AuditSpec, game: Game) -> None:
    """SpecError when a job's rollout would not fit in this machine's memory."""
    memory = _machine_memory()
    if memory is None:
        return
    obs = max(int(np.prod(space.shape or (1,))) for space in game.observation_spaces)
    action = max(int(np.prod(space.shape or (1,))) for space in game.action_spaces)
    settings = [
        (f"attacks[{i}].ppo", a.ppo, isinstance(a, GuidedAttackSpec))
        for i, a in enumerate(spec.attacks)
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


def check_executor(executor: ExecutorSpec) -> None:
    """SpecError when a job would ask a Ray started here for more CPUs than it will have (the
    job would wait forever, or Ray's start would fail), checked before Ray is started."""
    if executor.kind != "ray" or executor.address not in (None, "local"):
        return  # a cluster's size is known once connected; the executor checks it then
    from robustrl.audit.executors import default_workers

    cores = default_workers()
    if executor.address is None and executor.workers is not None:
        cpus, why = executor.workers, "executor.workers"
    else:
        cpus, why = cores, "the CPU cores this process may use"
    if executor.cpus_per_job > cpus:
        raise SpecError(
            [
                f"executor.cpus_per_job: a job asks for {executor.cpus_per_job} CPUs but the "
                f"local Ray cluster robustrl starts has {cpus} ({why}); it would wait forever. "
                "Lower cpus_per_job, or give a cluster's address"
            ]
        )


#: Command-line flag of each overridable field, for error messages.
_FLAGS = {
    ("attack", "method"): "--method",
    ("attack", "timesteps"): "--timesteps",
    ("attack", "seed"): "--seed",
    ("attack", "seeds"): "--seeds",
    ("defense", "mixes"): "--mix",
    ("defense", "timesteps"): "--timesteps",
    ("defense", "seeds"): "--seeds",
    ("defense", "method"): "--method",
    ("executor", "kind"): "--executor",
}


def _flag_problems(exc: ValidationError, section: str) -> list[str]:
    problems = []
    for error in exc.errors(include_url=False):
        loc = [str(p) for p in error["loc"]]
        flag = next((_FLAGS[(section, p)] for p in loc if (section, p) in _FLAGS), ".".join(loc))
        problems.append(f"{flag}: {error['msg'].removeprefix('Value error, ')}")
    return problems


def select_attacks(
    spec: AuditSpec,
    method: str | None = None,
    timesteps: int | None = None,
    seed: int | None = None,
    seeds: int | None = None,
) -> list[AttackSpecBase]:
    """The spec's attacks (only those of ``method``, or a default one of it), with overrides."""
    if method is not None and method not in ATTACK_SPEC_TYPES:
        known = ", ".join(ATTACK_SPEC_TYPES)
        raise SpecError(f"--method: expected one of {known}, got {method!r}")
    refused = ATTACK_SPEC_TYPES[method].refuses_game(spec.victim.game.id) if method else None
    if refused is not None:
        raise SpecError(f"--method: {refused}")
    if method is not None and method not in {a.method for a in spec.attacks}:
        try:
            chosen: list[AttackSpecBase] = [parse_attack({"method": method})]
        except ValidationError as exc:
            raise SpecError(_flag_problems(exc, "attack")) from exc
    else:
        chosen = [a for a in spec.attacks if method is None or a.method == method]
    given = {
        k: v
        for k, v in {"timesteps": timesteps, "seed": seed, "seeds": seeds}.items()
        if v is not None
    }
    if not given:
        return chosen
    out = []
    for attack in chosen:
        try:
            out.append(parse_attack({**attack.model_dump(), **given}))
        except ValidationError as exc:
            raise SpecError(_flag_problems(exc, "attack")) from exc
    return out


def with_overrides(
    spec: AuditSpec,
    *,
    mixes: list[float] | None = None,
    defense_timesteps: int | None = None,
    defense_seeds: int | None = None,
    executor: str | None = None,
    defense_method: str | None = None,
) -> AuditSpec:
    """``spec`` with the command line's defense and executor flags applied, validated again.

    Errors name the flag (``--mix: ...``); call it before anything is written.
    """
    defense = {
        k: v
        for k, v in {
            "mixes": mixes,
            "timesteps": defense_timesteps,
            "seeds": defense_seeds,
            "method": defense_method,
        }.items()
        if v is not None
    }
    if defense and spec.defense is not None:
        data = spec.model_dump(mode="json")
        data["defense"].update(defense)
        try:
            spec = AuditSpec.model_validate(data)
        except ValidationError as exc:
            raise SpecError(_flag_problems(exc, "defense")) from exc
    if executor is not None:
        if executor not in ("local", "ray"):
            raise SpecError(f"--executor: expected local or ray, got {executor!r}")
        settings = spec.executor.model_dump()
        settings["kind"] = executor
        if executor == "local":
            settings["address"] = None
        try:
            executor_spec = ExecutorSpec.model_validate(settings)
        except ValidationError as exc:
            raise SpecError(_flag_problems(exc, "executor")) from exc
        spec = spec.model_copy(update={"executor": executor_spec})
    return spec
