"""Evaluation: matches and their outcomes, statistics (Wilson, bootstrap across seeds, the
one-seed rule, time to threshold), paired comparisons of two methods across their seeds,
robustness and generalization.

Every layer that measures a policy (attacks, defenses, the audit) calls this package; nothing
else computes an interval or plays an evaluation match.
"""

from robustrl.evaluation.matches import (
    EVALUATION_ENVS,
    MatchResult,
    evaluate_policies,
    evaluation_game,
    play_match,
)
from robustrl.evaluation.stats import (
    CI_BOOTSTRAP,
    CI_ONE_SEED,
    across_seeds,
    aggregate,
    bootstrap_interval,
    first_reaching,
    interquartile_mean,
    wilson_interval,
)

__all__ = [
    "CI_BOOTSTRAP",
    "CI_ONE_SEED",
    "EVALUATION_ENVS",
    "MatchResult",
    "across_seeds",
    "aggregate",
    "bootstrap_interval",
    "evaluate_policies",
    "evaluation_game",
    "first_reaching",
    "interquartile_mean",
    "play_match",
    "wilson_interval",
]
