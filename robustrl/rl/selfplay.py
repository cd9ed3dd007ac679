"""Self-play: train agents against a growing pool of their own past snapshots.

Symmetric games (pong, sumo) train one policy; observations are in each seat's own mirrored
frame, so the same policy plays either seat. Asymmetric games (you_shall_not_pass) train one
policy per seat in alternating rounds, each round against snapshots of the other seat.
Optionally, scripted players (the pong ball tracker, random) join the pool with a fixed share of
the episodes, so agents also learn to beat them; the card records the pool.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from robustrl.errors import RobustRLError
from robustrl.evaluation import evaluation_game, play_match
from robustrl.games import make
from robustrl.games.base import Game
from robustrl.games.scripted import scripted_player
from robustrl.migrations import ROUND_FORMAT, upgrade
from robustrl.policies.actor import ScriptedActor, TorchActor
from robustrl.policies.actor_critic import ActorCritic, Architecture, architecture_for
from robustrl.policies.card import PolicyCard
from robustrl.policies.io import save_policy
from robustrl.rl import checkpoint
from robustrl.rl.opponents import EnsembleActor, OpponentPool, PoolMember
from robustrl.rl.ppo import Extension, PPOTrainer
from robustrl.rl.progress import TrainingProgress
from robustrl.specs import GameSpec, PPOConfig
from robustrl.storage import ensure_dir, write_json


@dataclass
class SelfPlayConfig:
    """Settings of a self-play run beyond PPO's own."""

    snapshot_every: int = 10
    """Iterations between snapshots of the learner added to the pool."""
    pool_size: int = 20
    """Most snapshots kept; the oldest (never the first) is replaced when full."""
    scripted: Sequence[str] = ()
    """Scripted players that join the pool (e.g. tracker, random)."""
    scripted_share: float = 0.3
    """Share of episodes played against the scripted players together."""
    rounds: int = 10
    """Asymmetric games: alternating training rounds (seat 0, seat 1, seat 0, ...)."""
    eval_episodes: int = 200
    """Episodes of the evaluations recorded on the cards."""
    eval_seed: int = 1_000_000
    """First episode seed of those evaluations (apart from training seeds)."""


class SnapshotPool(Extension):
    """Keeps frozen snapshots of a learner and makes them the opponents of the other seat."""

    name = "snapshots"

    def __init__(
        self,
        arch: Architecture,
        scripted: list[PoolMember],
        config: SelfPlayConfig,
        initial: list[dict[str, torch.Tensor]],
    ) -> None:
        self.arch, self.scripted, self.config = arch, scripted, config
        self.snapshots: list[dict[str, torch.Tensor]] = list(initial)

    def members(self) -> list[PoolMember]:
        """The pool: snapshots share ``1 - scripted_share`` of the episodes, scripted the rest."""
        out = []
        snapshot_weight = (1.0 - self.config.scripted_share) if self.scripted else 1.0
        models = []
        for state in self.snapshots:
            model = ActorCritic(self.arch)
            model.load_state_dict(state)
            models.append(model)
        batched = EnsembleActor(models) if self.arch.action.kind == "box" else None
        for i, model in enumerate(models):
            weight = snapshot_weight / len(models)
            if batched is not None:
                out.append(
                    PoolMember(f"snapshot-{i}", None, weight, ensemble=batched, ensemble_index=i)
                )
            else:
                out.append(PoolMember(f"snapshot-{i}", TorchActor(model), weight))
        for member in self.scripted:
            out.append(
                PoolMember(
                    member.name, member.actor, self.config.scripted_share / len(self.scripted)
                )
            )
        return out

    def add(self, policy: torch.nn.Module) -> None:
        """Snapshot the learner, replacing the oldest but the first when the pool is full."""
        state = copy.deepcopy(policy.state_dict())
        if len(self.snapshots) >= self.config.pool_size:
            self.snapshots.pop(1 if len(self.snapshots) > 1 else 0)
        self.snapshots.append(state)

    def on_iteration(self, trainer: PPOTrainer, metrics: dict[str, Any]) -> None:
        if trainer.iteration % self.config.snapshot_every == 0:
            self.add(trainer.policy)
            trainer.opponents.set_members(self.members())
        metrics["pool_size"] = len(self.snapshots)

    def state_dict(self) -> dict[str, Any]:
        return {"snapshots": self.snapshots}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state.get("snapshots"):
            self.snapshots = list(state["snapshots"])


@dataclass
class SelfPlayResult:
    """What a self-play run produced."""

    game: dict[str, Any]
    timesteps: int
    seed: int
    wall_s: float
    """Training seconds of every process that trained (a resumed run counts the earlier
    ones), plus this call's evaluations and saving."""
    steps_per_s: float
    """Steps trained by this call per second of its training (0 if it trained nothing)."""
    agents: list[dict[str, Any]] = field(default_factory=list)
    wall_complete: bool = True
    """False when a resumed checkpoint or round does not know the time spent before it (its
    ``elapsed`` or ``wall_s`` is null): ``wall_s`` then misses that time."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (the ``--json`` output of ``robustrl selfplay``)."""
        out = self.__dict__.copy()
        if self.wall_complete:
            del out["wall_complete"]  # written only when false, as in the attack results
        return out


@dataclass
class _Trained:
    """What one self-play mode trained: its agents, and the steps and seconds it took."""

    agents: list[dict[str, Any]]
    steps: int
    wall_s: float
    """Training seconds over every process (earlier ones from the checkpoints)."""
    wall_complete: bool
    here_s: float
    """Seconds this process spent training."""
    here_steps: int
    """Steps this process trained."""


def evaluate_against_scripted(
    game_spec: GameSpec, model: ActorCritic, seat: int, episodes: int, seed: int
) -> dict[str, Any]:
    """Win/tie/loss of a policy against every scripted player that fits the game."""
    game = evaluation_game(game_spec, episodes, seed)
    names = ["random", "passive"] + (["tracker"] if game.id == "pong" else [])
    out = {}
    for name in names:
        opponent = ScriptedActor(scripted_player(name, game, 1 - seat, seed=seed))
        result = play_match(game, seat, TorchActor(model), opponent, episodes, seed)
        out[f"vs_{name}"] = result.to_dict()
    return out


def _scripted_members(game: Game, seat: int, names: Sequence[str], seed: int) -> list[PoolMember]:
    members = []
    for name in names:
        try:
            player = scripted_player(name, game, seat, seed=seed)
        except RobustRLError as exc:
            raise RobustRLError(f"--scripted {name}: {exc}") from exc
        members.append(PoolMember(name, ScriptedActor(player), deterministic=True))
    return members


@dataclass
class _Run:
    """What both self-play modes share: the game, the budget, the settings, the folder."""

    game: Game
    game_spec: GameSpec
    timesteps: int
    seed: int
    out: Path
    ppo: PPOConfig
    config: SelfPlayConfig
    resume: bool
    progress: bool

    def training(self, method: str, timesteps: int, **extra: Any) -> dict[str, Any]:
        """The ``training`` section of the cards."""
        config = self.config
        pool = {
            "snapshot_every": config.snapshot_every,
            "pool_size": config.pool_size,
            "scripted": list(config.scripted),
            "scripted_share": config.scripted_share,
        }
        return {
            "method": method,
            "timesteps": timesteps,
            "seed": self.seed,
            "ppo": self.ppo.model_dump(mode="json"),
            "pool": pool,
            **extra,
        }

    def save_agent(
        self, policy: ActorCritic, seat: int | None, name: str, training: dict[str, Any]
    ) -> dict[str, Any]:
        """Evaluate against the scripted players, save with the card, describe for the result."""
        card = _card(self.game_spec, self.game, seat, policy, training)
        eval_seat = 1 if seat is None else seat
        card.evaluation = evaluate_against_scripted(
            self.game_spec, policy, eval_seat, self.config.eval_episodes, self.config.eval_seed
        )
        path = save_policy(policy, self.out / name, card)
        return {"path": str(path), "seat": seat, "evaluation": card.evaluation}


def planned_timesteps(
    game_spec: GameSpec, timesteps: int, ppo: PPOConfig, config: SelfPlayConfig
) -> tuple[int, str]:
    """The steps self-play will train for ``timesteps``, and why they may differ.

    Training runs in whole rollouts of ``num_envs x num_steps`` steps; asymmetric games split
    the budget into ``rounds`` alternating rounds, each rounded up on its own.
    """
    batch = ppo.num_envs * ppo.num_steps
    with make(game_spec, num_envs=1) as probe:
        # one policy (at seat 0, against its snapshots at seat 1), or one per seat
        shared = probe.one_policy_plays_both_seats
    if shared:
        planned = max(1, math.ceil(timesteps / batch)) * batch
        why = f"whole rollouts of {ppo.num_envs} envs x {ppo.num_steps} steps"
    else:
        per_round = max(1, timesteps // config.rounds)
        planned = config.rounds * max(1, math.ceil(per_round / batch)) * batch
        why = (
            f"{config.rounds} alternating rounds, each whole rollouts of {ppo.num_envs} envs x "
            f"{ppo.num_steps} steps"
        )
    return planned, why


def selfplay(
    game_spec: GameSpec,
    timesteps: int,
    seed: int,
    out: str | Path,
    ppo: PPOConfig | None = None,
    config: SelfPlayConfig | None = None,
    resume: bool = True,
    progress: bool = True,
) -> SelfPlayResult:
    """Train agents by self-play and save them (with cards) under ``out``.

    Symmetric games write ``agent.safetensors``; asymmetric and turn-based ones
    ``seat0.safetensors`` and ``seat1.safetensors``. A run killed midway resumes from its
    checkpoints when run again.
    """
    ppo = ppo or PPOConfig()
    config = config or SelfPlayConfig()
    out = ensure_dir(out)
    torch.manual_seed(seed)
    game = make(game_spec, num_envs=ppo.num_envs, seed=seed)
    start = time.perf_counter()
    run = _Run(game, game_spec, timesteps, seed, out, ppo, config, resume, progress)
    shared = game.one_policy_plays_both_seats
    trained = _selfplay_symmetric(run) if shared else _selfplay_alternating(run)
    # This call's own time outside training (evaluations, cards) plus every process's training.
    wall = time.perf_counter() - start - trained.here_s + trained.wall_s
    result = SelfPlayResult(
        game_spec.model_dump(mode="json"),
        trained.steps,
        seed,
        round(wall, 2),
        round(trained.here_steps / trained.here_s, 1) if trained.here_s > 0 else 0.0,
        trained.agents,
        trained.wall_complete,
    )
    write_json(out / "selfplay.json", result.to_dict())
    return result


def _round_state(state: dict[str, Any]) -> None:
    """A finished round's record must hold finite weights and a step count."""
    if not {"policy", "pool", "timesteps"} <= set(state):
        raise ValueError("it is not a finished self-play round")
    checkpoint.finite_tensors(state["policy"], "policy")


def _card(
    game_spec: GameSpec, game: Game, seat: int | None, model: ActorCritic, training: dict
) -> PolicyCard:
    shape = game.observation_spaces[0 if seat is None else seat].shape
    return PolicyCard.of(
        model, game_spec.model_dump(mode="json"), seat, list(shape), training=training
    )


def _selfplay_symmetric(run: _Run) -> _Trained:
    game, seat = run.game, 0
    arch = architecture_for(
        game.observation_spaces[seat], game.action_spaces[seat], run.ppo, layout=game.layouts[seat]
    )
    policy = ActorCritic(arch)
    scripted = _scripted_members(game, 1 - seat, run.config.scripted, run.seed)
    snapshots = SnapshotPool(arch, scripted, run.config, [copy.deepcopy(policy.state_dict())])
    pool = OpponentPool(snapshots.members(), game.num_envs, run.seed)
    trainer = PPOTrainer(
        game,
        seat,
        policy,
        pool,
        run.ppo,
        run.timesteps,
        run.seed,
        run.out,
        [snapshots],
        resume=run.resume,
    )
    label = f"selfplay {game.id} seed {run.seed}"
    began = time.perf_counter()
    with TrainingProgress(label, trainer.total_timesteps, run.progress) as bar:
        result = trainer.train(bar)
    here = time.perf_counter() - began
    training = run.training(
        "selfplay", trainer.global_step, **_wall_fields(result.wall_s, result.wall_complete)
    )
    agents = [run.save_agent(policy, None, "agent.safetensors", training)]
    return _Trained(
        agents, trainer.global_step, result.wall_s, result.wall_complete, here, result.trained_steps
    )


def _wall_fields(wall_s: float, complete: bool) -> dict[str, Any]:
    """The card's training time: its seconds, and a flag only when they miss earlier time."""
    return {"wall_s": round(wall_s, 1), **({} if complete else {"wall_complete": False})}


def _selfplay_alternating(run: _Run) -> _Trained:
    game, ppo, config, seed = run.game, run.ppo, run.config, run.seed
    archs = [
        architecture_for(
            game.observation_spaces[s], game.action_spaces[s], ppo, layout=game.layouts[s]
        )
        for s in (0, 1)
    ]
    policies = [ActorCritic(a) for a in archs]
    pools = [[copy.deepcopy(p.state_dict())] for p in policies]  # snapshots of each seat
    per_round = max(1, run.timesteps // config.rounds)
    steps = here_steps = 0
    wall = here = 0.0
    complete = True
    for r in range(config.rounds):
        seat = r % 2
        round_dir = run.out / f"round-{r:02d}"
        done_marker = round_dir / "done.pt"
        state = checkpoint.load(done_marker, _round_state) if run.resume else None
        if state is not None:
            state = upgrade("selfplay-round", state, done_marker)
            policies[seat].load_state_dict(state["policy"])
            pools[seat] = list(state["pool"])
            steps += int(state["timesteps"])
            if state["wall_s"] is None:  # the round's time is unknown
                complete = False
            else:
                wall += float(state["wall_s"])
            continue
        scripted = _scripted_members(game, 1 - seat, config.scripted, seed + r)
        other = SnapshotPool(archs[1 - seat], scripted, config, pools[1 - seat])
        mine = SnapshotPool(archs[seat], [], config, pools[seat])
        pool = OpponentPool(other.members(), game.num_envs, seed + r)
        trainer = PPOTrainer(
            game,
            seat,
            policies[seat],
            pool,
            ppo,
            per_round,
            seed + r,
            round_dir,
            resume=run.resume,
        )
        label = f"selfplay {game.id} round {r + 1}/{config.rounds} ({game.seat_names[seat]})"
        began = time.perf_counter()
        with TrainingProgress(label, trainer.total_timesteps, run.progress) as bar:
            result = trainer.train(bar)
        here += time.perf_counter() - began
        here_steps += result.trained_steps
        wall += result.wall_s
        complete = complete and result.wall_complete
        mine.add(policies[seat])
        pools[seat] = mine.snapshots
        steps += trainer.global_step
        state = {
            "format": ROUND_FORMAT,
            "policy": policies[seat].state_dict(),
            "pool": pools[seat],
            "timesteps": trainer.global_step,
            # None: unknown, and it stays so when the run is resumed again.
            "wall_s": result.wall_s if result.wall_complete else None,
        }
        checkpoint.save(done_marker, state)
    training = run.training(
        "selfplay-alternating", steps, rounds=config.rounds, **_wall_fields(wall, complete)
    )
    agents = [
        run.save_agent(policies[seat], seat, f"seat{seat}.safetensors", training) for seat in (0, 1)
    ]
    return _Trained(agents, steps, wall, complete, here, here_steps)
