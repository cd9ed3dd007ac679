"""Where a pong attack's wall time goes, phase by phase.

    python benchmarks/profile_attack.py --method baseline --timesteps 300000
    python benchmarks/profile_attack.py --method guided --timesteps 300000
    PYTHONPATH=/path/to/older/checkout python benchmarks/profile_attack.py ...   # before/after

Trains one adversary against the shipped pong victim in this process (one torch thread, as a
worker runs) with the phases timed by wrapping the functions that do them: the rollout (and
inside it the adversary's policy calls, the victim's, and the game's steps), the guided term's
surrogate fitting and explainer, the PPO update (and inside it the guided loss), the learning
curve's evaluation games, the final evaluation, the metrics log and the checkpoints. A phase
counts only its outermost call, so nested calls are not counted twice, and the policy and game
calls count only inside the rollout (the evaluation games call them too); "rest" is what no
phase covers (loading the victim, the optimizer's setup, the adversary's card and file). Only
names present in the imported robustrl are wrapped, so the script also profiles older checkouts
for a before/after table.
"""

from __future__ import annotations

import argparse
import collections
import functools
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

SECONDS: collections.Counter[str] = collections.Counter()
CALLS: collections.Counter[str] = collections.Counter()
_DEPTH: collections.Counter[str] = collections.Counter()


def _wrap(owner: Any, name: str, phase: str, within: str | None = None) -> None:
    """Time ``owner.name`` under ``phase`` (outermost calls only, and with ``within`` only the
    calls made inside that phase); skip names that are absent."""
    fn = getattr(owner, name, None)
    if fn is None:
        return

    @functools.wraps(fn)
    def timed(*args: Any, **kwargs: Any) -> Any:
        if within is not None and _DEPTH[within] == 0:
            return fn(*args, **kwargs)
        _DEPTH[phase] += 1
        began = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            _DEPTH[phase] -= 1
            if _DEPTH[phase] == 0:
                SECONDS[phase] += time.perf_counter() - began
                CALLS[phase] += 1

    setattr(owner, name, timed)


def _wrap_everywhere(module_attr: str, original: Any, phase: str) -> None:
    """Wrap a function that other robustrl modules imported by name."""
    for module in list(sys.modules.values()):
        named = module is not None and module.__name__.startswith("robustrl")
        if named and getattr(module, module_attr, None) is original:
            _wrap(module, module_attr, phase)


#: (phase, parent): the table indents a phase under the phase that contains it.
PHASES = [
    ("setup (trainer, games, buffers)", None),
    ("rollout", None),
    ("adversary policy", "rollout"),
    ("victim policy", "rollout"),
    ("game steps", "rollout"),
    ("surrogate fitting", None),
    ("explainer", None),
    ("update", None),
    ("guided loss", "update"),
    ("learning-curve evaluation", None),
    ("final evaluation", None),
    ("metrics log", None),
    ("checkpoints", None),
]


def instrument() -> None:
    """Wrap the phases of the imported robustrl."""
    import robustrl.attacks.guided as guided
    import robustrl.attacks.surrogates as surrogates
    import robustrl.attacks.training as training
    import robustrl.evaluation.matches as matches
    import robustrl.games.base as games
    import robustrl.policies.actor_critic as actor_critic
    import robustrl.rl.callbacks as callbacks
    import robustrl.rl.opponents as opponents
    import robustrl.rl.ppo as ppo

    _wrap(ppo.PPOTrainer, "__init__", "setup (trainer, games, buffers)")
    _wrap(ppo.PPOTrainer, "collect", "rollout")
    for name in ("act", "sample", "value"):  # act: one fused call; older releases: the others
        _wrap(actor_critic.ActorCritic, name, "adversary policy", within="rollout")
    _wrap(opponents.OpponentPool, "act", "victim policy", within="rollout")
    _wrap(games.Game, "step", "game steps", within="rollout")
    _wrap(surrogates.SurrogateTrainer, "fit", "surrogate fitting")
    _wrap(guided, "importance", "explainer")
    _wrap(ppo.PPOTrainer, "update", "update")
    _wrap(guided.GuidedTerm, "loss", "guided loss")
    _wrap(callbacks.PeriodicEvaluation, "on_iteration", "learning-curve evaluation")
    _wrap(ppo.PPOTrainer, "save_checkpoint", "checkpoints")
    _wrap(ppo, "append_line", "metrics log")
    play_match = matches.play_match
    _wrap_everywhere("play_match", play_match, "evaluation games")
    _wrap(training, "match", "final evaluation")


def _win_rate(final: Any) -> float:
    return float(final["win_rate"] if isinstance(final, dict) else final.win_rate)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--method", default="baseline", choices=["baseline", "guided"])
    parser.add_argument("--timesteps", type=int, default=300_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(name, "1")

    import robustrl
    from robustrl.attacks.training import train_adversary
    from robustrl.specs import EvalSpec, VictimSpec

    try:
        from robustrl.specs import parse_attack

        attack = parse_attack({"method": args.method, "timesteps": args.timesteps, "seeds": 1})
    except ImportError:  # releases before the attack registry
        from robustrl.specs import AttackSpec

        attack = AttackSpec(method=args.method, timesteps=args.timesteps, seeds=1)
    instrument()
    victim = VictimSpec(game="pong", policy="zoo:pong/victim", seat=1)
    out = Path(tempfile.mkdtemp(prefix="robustrl-profile-"))
    try:
        began = time.perf_counter()
        result = train_adversary(victim, attack, EvalSpec(), args.seed, out, progress=False)
        wall = time.perf_counter() - began
    finally:
        shutil.rmtree(out, ignore_errors=True)
    print(f"robustrl {Path(robustrl.__file__).parent}")
    print(f"load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(
        f"{args.method} seed {args.seed}: {result.timesteps:,} env-steps in {wall:.2f} s "
        f"({result.timesteps / wall:,.0f} env-steps/s overall); "
        f"final win rate {_win_rate(result.final):.3f}"
    )
    covered = 0.0
    print(f"  {'phase':30s} {'seconds':>8s} {'share':>6s} {'calls':>8s}")
    for phase, parent in [*PHASES, ("evaluation games", None)]:
        if CALLS[phase] == 0:
            continue
        if parent is None and phase != "evaluation games":
            covered += SECONDS[phase]
        name = ("  " if parent else "") + phase
        print(
            f"  {name:30s} {SECONDS[phase]:8.2f} {100 * SECONDS[phase] / wall:5.1f}% "
            f"{CALLS[phase]:8d}"
        )
    print(f"  {'rest':30s} {wall - covered:8.2f} {100 * (wall - covered) / wall:5.1f}%")
    print("  (evaluation games: every match played, inside the two evaluation phases)")


if __name__ == "__main__":
    main()
