"""The defense: harden the victim on episode mixes, attack it again, measure what it kept.

One job per (mix, seed) (:func:`defense_job`), a pure function of its inputs, in a folder keyed
by their content hash. For ``rounds: K`` it runs K cycles inside that job:

1. retrain the victim (from the previous round's weights) with PPO, every episode against an
   adversary from the pool with probability ``mix``, else against a regular training agent;
2. train a *fresh* adversary against the hardened victim with the original attack's spec and
   budget (the re-attack), and add it to the adversary pool of the next round.

The job then measures the final hardened victim: robustness against the original adversaries
and against its own re-attack (1 - the adversary's win rate), and generalization (its win rate
against held-out regular agents that no defense saw). Each round's victim is saved as a normal
policy whose card records the defense.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from robustrl.attacks.runner import job_key, train_adversary
from robustrl.attacks.victim import VictimHandle
from robustrl.errors import RobustRLError
from robustrl.evaluation import MatchResult, play_match, wilson_interval
from robustrl.games import make
from robustrl.games.base import Game
from robustrl.jobs import JobFolder, content_key, policy_identity, run_job, victim_identity
from robustrl.policies.actor import Actor, TorchActor
from robustrl.policies.actor_critic import ActorCritic
from robustrl.policies.card import PolicyCard
from robustrl.policies.io import load_policy, save_policy
from robustrl.rl.ppo import Extension
from robustrl.specs import AttackSpec, DefenseSpec, EvalSpec, PolicyRef, VictimSpec
from robustrl.storage import inside, sha256_file

from .pools import load_regular
from .retrain import pool_members, retrain_policy

VICTIM_FILE = "victim.safetensors"


@dataclass(frozen=True)
class DefenseInputs:
    """Everything a defense job depends on besides its mix and seed (picklable)."""

    victim: VictimSpec
    victim_seat: int
    attack: AttackSpec
    #: The adversary pool: paths relative to the run directory.
    adversaries: tuple[str, ...]
    regulars: tuple[str, ...]
    heldout: tuple[str, ...]
    defense: DefenseSpec
    evaluation: EvalSpec

    def key(self, mix: float, seed: int, root: Path) -> str:
        """Content hash of the job (policies by the bytes of their files)."""
        defense = self.defense.model_dump(mode="json")
        for varying in ("mixes", "seeds", "seed"):
            defense.pop(varying, None)
        return content_key(
            {
                "victim": victim_identity(self.victim),
                "seat": self.victim_seat,
                "attack": self.attack.digest(),
                "adversaries": [sha256_file(inside(root, p)) for p in self.adversaries],
                "regulars": [policy_identity(r) for r in self.regulars],
                "heldout": [policy_identity(r) for r in self.heldout],
                "defense": defense,
                "evaluation": self.evaluation.digest(),
                "mix": mix,
                "seed": seed,
            }
        )


def mix_folder(mix: float) -> str:
    """The folder name of one mix: ``mix-0.50``."""
    return f"mix-{mix:.2f}"


# -- evaluation ------------------------------------------------------------------------------


def _match(
    game: Game, seat: int, mine: Actor, theirs: Actor, evaluation: EvalSpec, offset: int
) -> MatchResult:
    return play_match(
        game,
        seat,
        mine,
        theirs,
        evaluation.episodes,
        evaluation.seed + offset,
        confidence=evaluation.confidence,
    )


def robustness_entry(adversary_wins: int, episodes: int, confidence: float) -> dict[str, Any]:
    """1 - the adversary's win rate, with the Wilson interval turned around."""
    lo, hi = wilson_interval(adversary_wins, episodes, confidence)
    return {
        "value": 1.0 - adversary_wins / episodes,
        "ci": [1.0 - hi, 1.0 - lo],
        "adversary_wins": adversary_wins,
        "episodes": episodes,
    }


def win_entry(results: list[MatchResult], names: list[str], confidence: float) -> dict[str, Any]:
    """Pooled win rate over several opponents, with the Wilson interval and per opponent."""
    wins = sum(r.wins for r in results)
    episodes = sum(r.episodes for r in results)
    return {
        "value": wins / episodes,
        "ci": list(wilson_interval(wins, episodes, confidence)),
        "wins": wins,
        "episodes": episodes,
        "per_opponent": {n: r.to_dict() for n, r in zip(names, results, strict=True)},
    }


def generalization(
    victim: Actor,
    game_spec: Any,
    victim_seat: int,
    heldout: tuple[str, ...] | list[str],
    evaluation: EvalSpec,
    game: Game | None = None,
) -> dict[str, Any]:
    """The victim's pooled win rate against the held-out regular agents.

    ``game`` (optional) is an evaluation game to reuse; every match resets it with its seed.
    """
    if not heldout:
        raise RobustRLError(
            "evaluation.heldout_regulars: no held-out regular agents to measure generalization "
            "(the zoo has none left for this game); list some"
        )
    own = game is None
    batch = evaluation_game(game_spec, evaluation) if game is None else game
    results = []
    for i, ref in enumerate(heldout):
        opponent = load_policy(ref, batch, 1 - victim_seat, seed=evaluation.seed).actor
        results.append(_match(batch, victim_seat, victim, opponent, evaluation, 31 * (i + 1)))
    if own:
        batch.close()
    return win_entry(results, list(heldout), evaluation.confidence)


def evaluation_game(game_spec: Any, evaluation: EvalSpec) -> Game:
    """The batched game that evaluations play on (up to 100 environments)."""
    return make(game_spec, num_envs=min(evaluation.episodes, 100), seed=evaluation.seed)


def robustness_vs(
    victim: Actor,
    game_spec: Any,
    victim_seat: int,
    adversaries: dict[str, Path],
    evaluation: EvalSpec,
) -> dict[str, Any]:
    """1 - the adversaries' pooled win rate against ``victim`` (each plays its mean action).

    ``adversaries`` maps the name each is reported under (its path in the run directory) to
    its file.
    """
    game = evaluation_game(game_spec, evaluation)
    adv_wins, episodes = 0, 0
    per: dict[str, Any] = {}
    for i, (name, path) in enumerate(adversaries.items()):
        adversary = load_policy(PolicyRef(ref=str(path)), game, 1 - victim_seat).actor
        result = _match(game, 1 - victim_seat, adversary, victim, evaluation, 7_919 + 53 * i)
        adv_wins += result.wins
        episodes += result.episodes
        per[name] = result.to_dict()
    game.close()
    return {**robustness_entry(adv_wins, episodes, evaluation.confidence), "per_adversary": per}


# -- one job ---------------------------------------------------------------------------------


def _extensions(inputs: DefenseInputs, game_spec: Any, seed: int) -> list[Extension]:
    """``method: guided`` retrains the victim with Algorithm 1 against its opponents."""
    if inputs.defense.method != "guided":
        return []
    from robustrl.attacks.guided import GuidedAttack

    guided = inputs.attack if inputs.attack.method == "guided" else AttackSpec(method="guided")
    game = make(game_spec, num_envs=1)
    opponent_seat = 1 - inputs.victim_seat
    handle = VictimHandle(None, opponent_seat, game.layouts[opponent_seat], True)
    return [GuidedAttack(guided.model_copy(update={"whitebox": False}), handle, game, seed)]


def _save_hardened(
    policy: ActorCritic,
    path: Path,
    observation_shape: list[int],
    base_card: PolicyCard | None,
    inputs: DefenseInputs,
    mix: float,
    seed: int,
    round_index: int,
    adversaries: list[str],
    timesteps: int,
) -> Path:
    seat = inputs.victim_seat
    card = PolicyCard(
        name=f"hardened/{mix_folder(mix)}/seed-{seed}/round-{round_index}",
        architecture=policy.arch.to_dict(),
        game=inputs.victim.game.model_dump(mode="json"),
        seat=seat,
        observation_shape=observation_shape,
        action=policy.arch.action.to_dict(),
        training={
            "method": f"defense/{inputs.defense.method}",
            "timesteps": timesteps,
            "seed": seed,
            "defense": {
                "mix": mix,
                "round": round_index,
                "rounds": inputs.defense.rounds,
                "base_victim": inputs.victim.policy.ref,
                "adversaries": adversaries,
                "regulars": list(inputs.regulars),
                "spec": inputs.defense.model_dump(mode="json"),
            },
            "previous": base_card.training if base_card is not None else None,
        },
    )
    return save_policy(policy, path, card)


def defense_job(
    inputs: DefenseInputs, mix: float, seed: int, folder: JobFolder, progress: bool = True
) -> dict[str, Any]:
    """Harden, re-attack and evaluate one (mix, seed); returns the job's result (JSON-ready).

    A finished, verified job in ``folder`` is reused; an interrupted one continues from its
    last checkpoints.
    """
    return run_job(folder, lambda: _defend(inputs, mix, seed, folder, progress))


def _defend(
    inputs: DefenseInputs, mix: float, seed: int, folder: JobFolder, progress: bool
) -> dict[str, Any]:
    out = folder.path
    torch.set_num_threads(1)
    spec, seat = inputs.victim, inputs.victim_seat
    probe = make(spec.game, num_envs=1)
    base = load_policy(spec.policy, probe, seat)
    if base.module is None:
        raise RobustRLError(
            f"victim.policy: {spec.policy.ref} is not a trainable network (scripted, "
            "TorchScript or Python policies cannot be retrained); give a robustrl or SB3 policy"
        )
    policy = base.module
    regulars = [
        (ref, load_regular(PolicyRef(ref=ref), probe, spec.game, 1 - seat, "defense.regulars"))
        for ref in inputs.regulars
    ]
    adversaries = list(inputs.adversaries)  # relative to the run directory
    rounds: list[dict[str, Any]] = []
    timesteps = 0
    hardened_ref = spec.policy
    for r in range(1, inputs.defense.rounds + 1):
        round_dir = out / f"round-{r}"
        entries = [
            (
                f"adversary-{i}",
                load_policy(PolicyRef(ref=str(folder.resolve(p))), probe, 1 - seat).actor,
                mix / len(adversaries),
            )
            for i, p in enumerate(adversaries)
        ]
        if regulars:
            entries += [(ref, rl.actor, (1.0 - mix) / len(regulars)) for ref, rl in regulars]
        label = f"defense mix {mix:.2f} seed {seed}" + (
            f" round {r}" if inputs.defense.rounds > 1 else ""
        )
        policy, retrained = retrain_policy(
            policy,
            spec.game,
            seat,
            pool_members(entries),
            inputs.defense.ppo,
            inputs.defense.timesteps,
            seed * 1_000 + r,
            round_dir,
            warmup_steps=inputs.defense.value_warmup_steps,
            progress=progress,
            label=label,
            extensions=_extensions(inputs, spec.game, seed),
        )
        timesteps += retrained.timesteps
        path = _save_hardened(
            policy,
            round_dir / VICTIM_FILE,
            list(probe.observation_spaces[seat].shape),
            base.card,
            inputs,
            mix,
            seed,
            r,
            adversaries,
            timesteps,
        )
        hardened_ref = PolicyRef(ref=str(path))
        hardened = VictimSpec(
            game=spec.game, policy=hardened_ref, seat=seat, deterministic=spec.deterministic
        )
        reattack_job = folder.child(
            f"round-{r}/reattack",
            job_key(hardened, inputs.attack, inputs.evaluation, seed),
            f"re-attack of mix {mix:.2f} seed {seed} round {r}",
        )
        reattack = train_adversary(
            hardened, inputs.attack, inputs.evaluation, seed, reattack_job, progress
        )
        rounds.append(
            {
                "round": r,
                "victim": folder.relative(path),
                "retrain": retrained.__dict__,
                "reattack": {
                    "adversary": reattack.adversary,
                    "final": reattack.final,
                    "timesteps_to_threshold": reattack.timesteps_to_threshold,
                    "curve": reattack.curve,
                },
            }
        )
        adversaries.append(reattack.adversary)
    probe.close()
    final_victim = TorchActor(policy, policy.is_discrete)  # the weights just saved as hardened_ref
    last = rounds[-1]["reattack"]["final"]
    originals = {p: folder.resolve(p) for p in inputs.adversaries}
    return {
        "mix": mix,
        "seed": seed,
        "victim": folder.relative(hardened_ref.ref),
        "timesteps": timesteps,
        "robustness_vs_original_adversary": robustness_vs(
            final_victim, spec.game, seat, originals, inputs.evaluation
        ),
        "robustness_vs_reattack": robustness_entry(
            int(last["wins"]), int(last["episodes"]), inputs.evaluation.confidence
        ),
        "generalization": generalization(
            final_victim, spec.game, seat, inputs.heldout, inputs.evaluation
        ),
        "rounds": rounds,
    }
