"""Training adversaries against a frozen victim: one seed at a time, then across seeds.

A seed's job is a pure function of (victim spec, attack spec, evaluation spec, seed): it trains
the adversary with PPO (plus the guided term for ``method: guided``) against the victim embedded
in the game, evaluates it every ``eval_every`` timesteps on held-out seeds for the learning
curve, evaluates it once more with ``evaluation.episodes`` episodes at the end, and saves it as
a normal policy with its card. Everything lands in the seed's folder; a killed job resumes from
its checkpoint.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch

from robustrl.attacks.victim import VictimHandle, load_victim
from robustrl.errors import RobustRLError
from robustrl.evaluation import MatchResult, aggregate, play_match
from robustrl.games import make
from robustrl.jobs import JobFolder, content_key, run_job, victim_identity
from robustrl.policies.actor import TorchActor
from robustrl.policies.actor_critic import ActorCritic, architecture_for
from robustrl.policies.card import PolicyCard
from robustrl.policies.io import save_policy
from robustrl.progress import TrainingProgress
from robustrl.rl.callbacks import PeriodicEvaluation
from robustrl.rl.opponents import OpponentPool, PoolMember
from robustrl.rl.ppo import Extension, PPOTrainer
from robustrl.specs import AttackSpec, EvalSpec, VictimSpec

ADVERSARY_FILE = "adversary.safetensors"


@dataclass
class SeedResult:
    """One trained adversary: its learning curve and final evaluation against the victim."""

    seed: int
    timesteps: int
    wall_s: float
    steps_per_s: float
    curve: list[dict[str, float]]
    final: dict[str, Any]
    timesteps_to_threshold: int | None
    adversary: str
    metrics: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return asdict(self)


@dataclass
class AttackResult:
    """An attack over all its seeds (the ``--json`` output of ``robustrl attack``)."""

    method: str
    label: str
    seeds: list[int]
    timesteps: int
    wall_s: float
    steps_per_s: float
    curve: dict[str, list[dict[str, float]]]
    final: dict[str, Any]
    timesteps_to_threshold: dict[str, int | None]
    per_seed: list[dict[str, Any]]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return asdict(self)


def job_key(victim: VictimSpec, attack: AttackSpec, evaluation: EvalSpec, seed: int) -> str:
    """Content hash of everything a seed's result depends on (the victim by its files)."""
    return content_key(
        {
            "victim": victim_identity(victim),
            "attack": attack.digest(),
            "evaluation": evaluation.digest(),
            "seed": seed,
        }
    )


def first_reaching(curve: list[dict[str, float]], threshold: float) -> int | None:
    """Timesteps of the first curve point at or above ``threshold`` (sample efficiency)."""
    for point in curve:
        if point["win_rate"] >= threshold:
            return int(point["timesteps"])
    return None


def _extensions(attack: AttackSpec, victim: VictimHandle, game: Any, seed: int) -> list[Extension]:
    if attack.method == "baseline":
        return []
    from robustrl.attacks.guided import GuidedAttack

    return [GuidedAttack(attack, victim, game, seed)]


def train_adversary(
    victim: VictimSpec,
    attack: AttackSpec,
    evaluation: EvalSpec,
    seed: int,
    folder: JobFolder,
    progress: bool = True,
) -> SeedResult:
    """Train and evaluate one adversary (seed ``seed``) against ``victim`` in ``folder``.

    A finished, verified job in ``folder`` is reused; an interrupted one continues from its
    last checkpoint.
    """

    def compute() -> dict[str, Any]:
        return _train(victim, attack, evaluation, seed, folder, progress).to_dict()

    return SeedResult(**run_job(folder, compute))


def _train(
    victim: VictimSpec,
    attack: AttackSpec,
    evaluation: EvalSpec,
    seed: int,
    folder: JobFolder,
    progress: bool,
) -> SeedResult:
    out = folder.path
    torch.set_num_threads(1)
    ppo = attack.ppo
    game = make(victim.game, num_envs=ppo.num_envs, seed=seed)
    handle = load_victim(victim, game, whitebox=attack.whitebox)
    seat = 1 - handle.seat
    torch.manual_seed(seed)
    policy = ActorCritic(
        architecture_for(game.observation_spaces[seat], game.action_spaces[seat], ppo)
    )
    pool = OpponentPool(
        [PoolMember("victim", handle, deterministic=victim.deterministic)], ppo.num_envs, seed
    )

    eval_game = make(victim.game, num_envs=min(attack.eval_episodes, 100), seed=evaluation.seed)

    def evaluate(model: ActorCritic, episodes: int = attack.eval_episodes) -> MatchResult:
        return play_match(
            eval_game,
            seat,
            TorchActor(model),
            handle,
            episodes,
            evaluation.seed,
            confidence=evaluation.confidence,
        )

    curve = PeriodicEvaluation(evaluate, attack.eval_every)
    extensions = [*_extensions(attack, handle, game, seed), curve]
    trainer = PPOTrainer(
        game, seat, policy, pool, ppo, attack.timesteps, seed, out, extensions, resume=True
    )
    label = f"{attack.label} seed {seed}"
    start = time.perf_counter()
    with TrainingProgress(label, trainer.total_timesteps, progress) as bar:
        trained = trainer.train(bar)
    wall = time.perf_counter() - start
    final_game = make(victim.game, num_envs=min(evaluation.episodes, 100), seed=evaluation.seed)
    final = play_match(
        final_game,
        seat,
        TorchActor(policy),
        handle,
        evaluation.episodes,
        evaluation.seed + 7_919,
        confidence=evaluation.confidence,
    )
    card = PolicyCard(
        name=f"adversary/{attack.label}/seed-{seed}",
        architecture=policy.arch.to_dict(),
        game=victim.game.model_dump(mode="json"),
        seat=seat,
        observation_shape=list(game.observation_spaces[seat].shape),
        action=policy.arch.action.to_dict(),
        training={
            "method": f"attack/{attack.method}",
            "timesteps": trainer.global_step,
            "seed": seed,
            "victim": victim.model_dump(mode="json"),
            "attack": attack.model_dump(mode="json"),
            "attack_digest": attack.digest(),
        },
        evaluation={"vs_victim": final.to_dict()},
    )
    path = save_policy(policy, out / ADVERSARY_FILE, card)
    for batch in (game, eval_game, final_game):
        batch.close()
    return SeedResult(
        seed=seed,
        timesteps=trainer.global_step,
        wall_s=round(wall, 2),
        steps_per_s=round(trained.steps_per_s, 1),
        curve=curve.curve,
        final=final.to_dict(),
        timesteps_to_threshold=first_reaching(curve.curve, evaluation.threshold),
        adversary=folder.relative(path),
        metrics={k: v for k, v in trained.last_metrics.items() if isinstance(v, (int, float))},
    )


def summarize(attack: AttackSpec, results: list[SeedResult], evaluation: EvalSpec) -> AttackResult:
    """Aggregate the seeds of one attack: final win rate across seeds with a bootstrap interval."""
    if not results:
        raise RobustRLError("no seeds to summarize")
    win_rates = [r.final["win_rate"] for r in results]
    wall = sum(r.wall_s for r in results)
    steps = sum(r.timesteps for r in results)
    final = {
        "per_seed": {
            str(r.seed): {
                "win_rate": r.final["win_rate"],
                "win_rate_ci": r.final["win_rate_ci"],
                "tie_rate": r.final["tie_rate"],
                "episodes": r.final["episodes"],
            }
            for r in results
        },
        "win_rate": aggregate(win_rates, evaluation.confidence, evaluation.bootstrap_samples),
    }
    if len(results) == 1:
        # One seed has no spread to bootstrap: its Wilson interval over episodes, labelled.
        final["win_rate"]["ci"] = list(results[0].final["win_rate_ci"])
        final["win_rate"]["ci_kind"] = "wilson, one seed"
    else:
        final["win_rate"]["ci_kind"] = "bootstrap across seeds"
    return AttackResult(
        method=attack.method,
        label=attack.label,
        seeds=[r.seed for r in results],
        timesteps=attack.timesteps,
        wall_s=round(wall, 2),
        steps_per_s=round(steps / wall, 1) if wall > 0 else 0.0,
        curve={str(r.seed): r.curve for r in results},
        final=final,
        timesteps_to_threshold={str(r.seed): r.timesteps_to_threshold for r in results},
        per_seed=[r.to_dict() for r in results],
    )


def seed_job(
    root: Path, parent: str, victim: VictimSpec, attack: AttackSpec, evaluation: EvalSpec, seed: int
) -> JobFolder:
    """``parent/seed-S-KEY``: a changed victim, attack or evaluation trains into a new folder."""
    key = job_key(victim, attack, evaluation, seed)
    return JobFolder(
        root, f"{parent}/seed-{seed}-{key[:10]}", key, f"attack {attack.label} seed {seed}"
    )
