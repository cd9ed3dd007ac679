"""Trainer extensions for periodic evaluation (learning curves)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from robustrl.evaluation import MatchResult
from robustrl.rl.ppo import Extension, PPOTrainer


class PeriodicEvaluation(Extension):
    """Evaluates the learner every ``every`` timesteps (and at the end) for a learning curve.

    ``evaluate(policy) -> MatchResult`` must use its own game and held-out seeds, so evaluating
    never disturbs training. The curve is checkpointed with the run.

    :param evaluate: plays the learner (``trainer.policy``) and returns the match's result.
    :param every: timesteps between two evaluations; the first comes once ``every`` timesteps
        are done, and the last iteration is always evaluated.
    """

    name = "evaluation"

    def __init__(self, evaluate: Callable[[Any], MatchResult], every: int) -> None:
        self.evaluate, self.every = evaluate, every
        self.curve: list[dict[str, float]] = []

    def _due(self, trainer: PPOTrainer) -> bool:
        last = self.curve[-1]["timesteps"] if self.curve else 0
        final = trainer.iteration >= trainer.num_iterations
        return final or trainer.global_step - last >= self.every

    def on_iteration(self, trainer: PPOTrainer, metrics: dict[str, Any]) -> None:
        if not self._due(trainer):
            return
        result = self.evaluate(trainer.policy)
        point = {
            "timesteps": trainer.global_step,
            "win_rate": result.win_rate,
            "tie_rate": result.tie_rate,
        }
        self.curve.append(point)
        metrics["eval_win_rate"] = result.win_rate
        metrics["eval_tie_rate"] = result.tie_rate

    def state_dict(self) -> dict[str, Any]:
        return {"curve": [dict(p) for p in self.curve]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.curve = [dict(p) for p in state.get("curve", [])]
