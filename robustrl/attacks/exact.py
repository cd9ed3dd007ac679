"""Method ``exact``: the best response to the victim, solved instead of learned (tic-tac-toe).

Every other method learns its adversary with PPO, and its win rate says how well that adversary
learned. On a game small enough to solve, the best response itself can be the adversary:

1. **Solve.** Expectimax over tic-tac-toe's whole game tree against the victim's own move
   probabilities (:func:`robustrl.evaluation.exact.tictactoe_best_response`; as the victim plays
   them: its argmax when ``victim.deterministic``) gives the best response's move at each of its
   boards and its exact (win, tie, loss) probabilities.
2. **Distill.** The adversary network (the architecture every attack's adversary has) learns
   those moves by cross-entropy, full batch with Adam, on the boards the best response reaches
   against the victim (:func:`~robustrl.evaluation.exact.tictactoe_reach`), each board's
   observation exactly as in play, until it gives every move at least ``min_probability`` (or
   ``max_epochs``). The other boards never occur against this victim.
3. **Verify.** The network's own exact value against the victim
   (:func:`~robustrl.evaluation.exact.tictactoe_value`), playing its argmax and sampling, is
   recorded beside the best response's, so a distillation that missed a move shows as a gap.

So the adversary is a normal policy file that plays wherever any adversary plays: the audit's
reports, the defense's re-attacks (a PSRO round's best response is then exact), detection. It
needs no environment step (its ``timesteps`` are 0).

A mixture victim (what PSRO ships) has a best response that infers the member from the game's
moves, which a network reading only the board cannot play. Against a mixture the network learns
the board-Markov best response instead (:mod:`robustrl.evaluation.exact_markov`: policy
improvement, exact in value, a lower bound on the best board-reading adversary), and the
belief-state best response's value is recorded beside it (``belief_exact_win``): the gap is
what the adversary's architecture leaves on the table.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from robustrl.attacks.registry import Attack, Fit, register
from robustrl.evaluation import MatchResult
from robustrl.evaluation.exact import (
    Cells,
    ExactValue,
    MixtureMoves,
    MoveProbs,
    PolicyMoves,
    tictactoe_best_response,
    tictactoe_mixture_best_response,
    tictactoe_reach,
    tictactoe_value,
    victim_model,
)
from robustrl.evaluation.exact_markov import (
    tictactoe_markov_best_response,
    tictactoe_mixture_reach,
    tictactoe_mixture_value,
)
from robustrl.policies.actor import TorchActor
from robustrl.policies.actor_critic import ActorCritic
from robustrl.policies.io import LoadedPolicy
from robustrl.specs import ExactAttackSpec, VictimSpec

#: Adam's step size for the distillation (a few hundred full-batch steps fit ~1,000 boards).
LEARNING_RATE = 3e-3
#: Distillation steps between checks of the stopping rule.
CHECK_EVERY = 25


@register
class ExactAttack(Attack):
    """The exact best response to a tic-tac-toe victim, distilled into an adversary network."""

    method = "exact"

    @property
    def settings(self) -> ExactAttackSpec:
        """The attack's spec (its distillation's limits)."""
        assert isinstance(self.spec, ExactAttackSpec)
        return self.spec

    def solve(
        self,
        policy: ActorCritic,
        victim: VictimSpec,
        seat: int,
        evaluate: Callable[[ActorCritic], MatchResult],
        progress: bool,
        label: str,
    ) -> Fit:
        """Solve the best response of seat ``seat`` to ``victim`` and distill it into
        ``policy`` (module docstring); its curve is one evaluation by play, at 0 timesteps."""
        started = time.perf_counter()
        with victim_model(victim.game, victim.policy, 1 - seat, victim.deterministic) as model:
            solution = _solve(model, seat)
            solved = time.perf_counter() - started
            boards = sorted(solution.reach)
            obs = torch.as_tensor(np.stack([model.observer.observe(b, seat) for b in boards]))
            moves = torch.as_tensor([solution.best.policy[b] for b in boards])
            epochs, lowest = distill_moves(
                policy, obs, moves, self.settings.max_epochs, self.settings.min_probability
            )
            adversary = LoadedPolicy(ref=label, actor=TorchActor(policy), module=policy)
            argmax, sampled = (
                solution.value(PolicyMoves(adversary, model.observer, seat, d))
                for d in (True, False)
            )
        seconds = time.perf_counter() - started
        best = solution.best
        if progress:
            print(
                f"[{label}] solved: the best response wins {best.win:.3f}, ties "
                f"{best.tie:.3f}{solution.note}; "
                f"distilled on {len(boards):,} boards in {epochs:,} steps, the network wins "
                f"{argmax[0]:.3f} ({seconds:.1f} s)",
                file=sys.stderr,
                flush=True,
            )
        point = evaluate(policy)
        metrics = {
            "exact_win": best.win,
            "exact_tie": best.tie,
            "exact_loss": best.loss,
            "victim_nodes": float(best.victim_nodes),
            "boards": float(len(boards)),
            "distill_epochs": float(epochs),
            "distill_lowest_probability": lowest,
            "adversary_exact_win": argmax[0],
            "adversary_exact_tie": argmax[1],
            "adversary_exact_win_sampling": sampled[0],
            "adversary_exact_tie_sampling": sampled[1],
            **solution.metrics,
        }
        return Fit(
            timesteps=0,
            wall_s=seconds,
            steps_per_s=0.0,
            curve=[{"timesteps": 0, "win_rate": point.win_rate, "tie_rate": point.tie_rate}],
            metrics=metrics,
            timing={"solve_s": round(solved, 2), "distill_s": round(seconds - solved, 2)},
        )


@dataclass
class Solution:
    """The best response the adversary network learns, where it learns it, and how its
    network's play is scored."""

    #: The best response (its moves and exact value against the victim).
    best: ExactValue
    #: The adversary's boards it reaches against the victim, with their probabilities.
    reach: dict[Cells, float]
    #: A move model's exact (win, tie, loss) against the victim.
    value: Callable[[MoveProbs], tuple[float, float, float]]
    #: Extra metrics (a mixture's belief-state value).
    metrics: dict[str, float] = field(default_factory=dict)
    #: Extra words for the progress line.
    note: str = ""


def _solve(model: PolicyMoves | MixtureMoves, seat: int) -> Solution:
    """One policy: its exact best response. A mixture: the board-Markov best response, which
    a network reading the board can play, beside the belief-state best response, which infers
    the member from the game's moves and is the mixture's true worst case
    (:mod:`robustrl.evaluation.exact_markov`)."""
    if isinstance(model, PolicyMoves):
        best = tictactoe_best_response(model, seat)
        return Solution(
            best,
            tictactoe_reach(best.policy, model, seat),
            lambda adversary: tictactoe_value(adversary, model, seat),
        )
    members, weights = model.members, model.weights
    best = tictactoe_markov_best_response(members, weights, seat)
    belief = tictactoe_mixture_best_response(members, weights, seat)
    return Solution(
        best,
        tictactoe_mixture_reach(best.policy, members, weights, seat),
        lambda adversary: tictactoe_mixture_value(adversary, members, weights, seat),
        metrics={"belief_exact_win": belief.win, "belief_exact_tie": belief.tie},
        note=f" reading the board (the belief-state best response {belief.win:.3f})",
    )


def distill_moves(
    policy: ActorCritic,
    obs: torch.Tensor,
    moves: torch.Tensor,
    max_epochs: int,
    min_probability: float,
) -> tuple[int, float]:
    """Fit ``policy``'s actor to play ``moves`` at ``obs`` (cross-entropy, full batch, Adam)
    until every move has at least ``min_probability`` or ``max_epochs`` steps ran; the steps
    taken and the lowest probability of a move then. Only the actor tower (and, for Box actions,
    its log-std) moves; the normalizer and critic are left as they are."""
    params = [p for name, p in policy.named_parameters() if not name.startswith("critic")]
    optimizer = torch.optim.Adam(params, lr=LEARNING_RATE)
    epochs = 0
    while True:
        with torch.no_grad():
            lowest = float(_move_probs(policy, obs, moves).min())
        if lowest >= min_probability or epochs >= max_epochs:
            return epochs, lowest
        for _ in range(min(CHECK_EVERY, max_epochs - epochs)):
            loss = -torch.log(_move_probs(policy, obs, moves).clamp_min(1e-12)).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            epochs += 1


def _move_probs(policy: ActorCritic, obs: torch.Tensor, moves: torch.Tensor) -> torch.Tensor:
    dist = policy.distribution(obs)
    return dist.log_prob(moves).exp()
