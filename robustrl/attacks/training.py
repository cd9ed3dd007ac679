"""Training adversaries against a frozen victim: one seed at a time, then across seeds.

Training one seed is a pure function of (victim spec, attack spec, evaluation spec, seed): the
adversary trains with PPO plus its attack method's extensions (:mod:`robustrl.attacks.registry`)
against the victim embedded in the game, is evaluated every ``eval_every`` timesteps on held-out
seeds for the learning curve and once more with ``evaluation.episodes`` episodes at the end, and
is saved as a normal policy with its card. Where its folder comes from, and whether a finished
one is reused, is the audit's business (:mod:`robustrl.audit.jobs`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import cast

import torch

from robustrl.attacks.registry import Attack, Fit, attack_for
from robustrl.attacks.victim import VictimHandle, load_victim
from robustrl.errors import RobustRLError
from robustrl.evaluation import (
    MatchResult,
    across_seeds,
    evaluation_game,
    first_reaching,
    play_match,
)
from robustrl.evaluation.measures import FINAL_OFFSET, game_for, match
from robustrl.games import make
from robustrl.games.base import Game
from robustrl.policies.actor import TorchActor
from robustrl.policies.actor_critic import ActorCritic, architecture_for
from robustrl.policies.card import PolicyCard
from robustrl.policies.io import save_policy
from robustrl.results import (
    AttackFinal,
    AttackResult,
    CurvePoint,
    MatchRecord,
    SeedAggregate,
    SeedFinal,
    SeedResult,
)
from robustrl.rl.callbacks import PeriodicEvaluation
from robustrl.rl.opponents import OpponentPool, PoolMember
from robustrl.rl.ppo import Extension, PPOTrainer
from robustrl.rl.progress import TrainingProgress
from robustrl.specs import AttackMethod, AttackSpecBase, EvalSpec, VictimSpec

ADVERSARY_FILE = "adversary.safetensors"


def train_adversary(
    victim: VictimSpec,
    attack: AttackSpecBase,
    evaluation: EvalSpec,
    seed: int,
    out: str | Path,
    progress: bool = True,
    extra_extensions: Sequence[Extension] = (),
    label: str | None = None,
) -> SeedResult:
    """Train and evaluate one adversary (seed ``seed``) against ``victim``; files under ``out``.

    The adversary trains with PPO plus its method's extensions (the attack registry), is
    evaluated every ``eval_every`` timesteps for the learning curve and once more with
    ``evaluation.episodes`` episodes at the end, and is saved with its card as
    ``out/adversary.safetensors``. A killed run continues from its checkpoint in ``out``.
    ``extra_extensions`` train with it after the method's (the audit passes the stealth
    penalty of an attack's ``detection_penalty``, :mod:`robustrl.detection.stealth`).
    ``label`` names the progress lines (default: ``LABEL seed N``; a defense's re-attack says
    so).
    """
    out = Path(out)
    method = attack_for(attack)
    ppo = attack.ppo
    with make(victim.game, num_envs=ppo.num_envs, seed=seed) as game:
        handle = load_victim(victim, game, whitebox=method.needs_network)
        seat = 1 - handle.seat
        torch.manual_seed(seed)
        policy = ActorCritic(
            architecture_for(
                game.observation_spaces[seat],
                game.action_spaces[seat],
                ppo,
                layout=game.layouts[seat],
            )
        )
        # Built before the curve's game, in the order training has always drawn its seeds.
        pool = None if method.solves else _victim_pool(method, handle, game, seed, ppo.num_envs)
        with evaluation_game(victim.game, attack.eval_episodes, evaluation.seed) as curve_game:

            def evaluate(model: ActorCritic) -> MatchResult:
                return play_match(
                    curve_game,
                    seat,
                    TorchActor(model),
                    handle,
                    attack.eval_episodes,
                    evaluation.seed,
                    confidence=evaluation.confidence,
                )

            label = label or f"{attack.label} seed {seed}"
            if pool is None:
                fit = method.solve(policy, victim, seat, evaluate, progress, label)
            else:
                fit = _train(
                    method, policy, pool, handle, game, seat, attack, seed, out, evaluate,
                    extra_extensions, progress, label,
                )  # fmt: skip
        with game_for(victim.game, evaluation) as final_game:
            final = match(final_game, seat, TorchActor(policy), handle, evaluation, FINAL_OFFSET)
        observation_shape = list(game.observation_spaces[seat].shape)
    card = PolicyCard.of(
        policy,
        victim.game.model_dump(mode="json"),
        seat,
        observation_shape,
        name=f"adversary/{attack.label}/seed-{seed}",
        training={
            "method": f"attack/{attack.method}",
            "timesteps": fit.timesteps,
            "seed": seed,
            "victim": victim.model_dump(mode="json"),
            "attack": attack.model_dump(mode="json"),
            "attack_digest": attack.digest(),
        },
        evaluation={"vs_victim": final.to_dict()},
    )
    path = save_policy(policy, out / ADVERSARY_FILE, card)
    return SeedResult(
        seed=seed,
        timesteps=fit.timesteps,
        wall_s=round(fit.wall_s, 2),
        wall_complete=fit.wall_complete,
        steps_per_s=round(fit.steps_per_s, 1),
        curve=[CurvePoint.model_validate(point) for point in fit.curve],
        final=MatchRecord(**final.to_dict()),
        timesteps_to_threshold=first_reaching(fit.curve, evaluation.threshold),
        adversary=str(path),
        metrics=fit.metrics,
        timing=fit.timing,
        **method.seed_details(seed),
    )


def _victim_pool(
    method: Attack, handle: VictimHandle, game: Game, seed: int, num_envs: int
) -> OpponentPool:
    """What the adversary trains against: the method's training opponent in the victim's seat."""
    opponent = method.training_opponent(handle, game, seed)
    return OpponentPool(
        [PoolMember("victim", opponent, deterministic=handle.deterministic)], num_envs, seed
    )


def _train(
    method: Attack,
    policy: ActorCritic,
    pool: OpponentPool,
    handle: VictimHandle,
    game: Game,
    seat: int,
    attack: AttackSpecBase,
    seed: int,
    out: Path,
    evaluate: Callable[[ActorCritic], MatchResult],
    extra_extensions: Sequence[Extension],
    progress: bool,
    label: str,
) -> Fit:
    """PPO plus the method's extensions against the victim, with the learning curve; a killed
    run continues from its checkpoint in ``out``."""
    ppo = attack.ppo
    curve = PeriodicEvaluation(evaluate, attack.eval_every)
    extensions = [*method.extensions(handle.target, game, seed), *extra_extensions, curve]
    trainer = PPOTrainer(
        game, seat, policy, pool, ppo, attack.timesteps, seed, out, extensions, resume=True
    )
    with TrainingProgress(label, trainer.total_timesteps, progress) as bar:
        trained = trainer.train(bar)
    return Fit(
        timesteps=trainer.global_step,
        wall_s=trained.wall_s,
        wall_complete=trained.wall_complete,
        steps_per_s=trained.steps_per_s,
        curve=curve.curve,
        metrics={
            k: v
            for k, v in trained.last_metrics.items()
            if isinstance(v, (int, float)) and not isinstance(v, bool)
        },
        # the phase seconds cover the whole run when its time is complete, else this call
        timing=phase_timing(
            trained.seconds, trained.timesteps if trained.wall_complete else trained.trained_steps
        ),
    )


def phase_timing(seconds: dict[str, float], steps: int) -> dict[str, float]:
    """Seconds per training phase and the env-steps/s of rollout and update alone."""
    timing = {f"{phase}_s": round(value, 2) for phase, value in seconds.items()}
    for phase in ("rollout", "update"):
        if seconds.get(phase):
            timing[f"{phase}_sps"] = round(steps / seconds[phase], 1)
    return timing


def summarize(
    attack: AttackSpecBase, results: list[SeedResult], evaluation: EvalSpec
) -> AttackResult:
    """Aggregate the seeds of one attack: the final win rate across seeds, with a bootstrap
    interval (or, for one seed, its Wilson interval, labelled)."""
    if not results:
        raise RobustRLError("no seeds to summarize")
    wall = sum(r.wall_s for r in results)
    steps = sum(r.timesteps for r in results)
    win_rate = across_seeds(
        [r.final.win_rate for r in results],
        [r.final.win_rate_ci for r in results],
        evaluation.confidence,
        evaluation.bootstrap_samples,
    )
    per_seed = {
        str(r.seed): SeedFinal(
            win_rate=r.final.win_rate,
            win_rate_ci=r.final.win_rate_ci,
            tie_rate=r.final.tie_rate,
            episodes=r.final.episodes,
        )
        for r in results
    }
    return AttackResult(
        # Every attack spec's method is one of AttackMethod (a Literal field of its subclass);
        # AttackResult validates it again.
        method=cast(AttackMethod, attack.method),
        label=attack.label,
        seeds=[r.seed for r in results],
        timesteps=attack.timesteps,
        timesteps_trained=max(r.timesteps for r in results),
        wall_s=round(wall, 2),
        steps_per_s=round(steps / wall, 1) if wall > 0 else 0.0,
        curve={str(r.seed): r.curve for r in results},
        final=AttackFinal(per_seed=per_seed, win_rate=SeedAggregate(**win_rate)),
        timesteps_to_threshold={str(r.seed): r.timesteps_to_threshold for r in results},
        per_seed=list(results),
    )
