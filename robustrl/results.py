"""Typed results: pydantic models of every part of ``results.json`` and of the jobs' results.

Each model is exactly what the audit writes today: the same keys, in the same order, with the
same nesting and types, so ``AuditResults.model_validate(data).model_dump(mode="json")``
gives ``data`` back key for key. Unknown keys are errors (``extra="forbid"``), every field has
a description, and ``schemas/results.schema.json`` is generated from :class:`AuditResults`.

Conventions of the data (kept from the dicts these models replace):

- Per-seed mappings are keyed by the training seed written as a string (``"0"``), because they
  are JSON object keys.
- A win rate or robustness of one evaluation is a *rate*: ``value`` (or ``win_rate``) with its
  Wilson interval ``ci`` (``win_rate_ci``) over the episodes played.
- A number across training seeds is an :class:`Aggregate`: mean, interquartile mean, min, max,
  a bootstrap interval of the mean and the values. Where one seed has no spread to bootstrap,
  ``ci`` is that seed's Wilson interval and ``ci_kind`` says so.
- Floats may be NaN where a ratio has a zero denominator (``generalization_retained`` of a
  victim with no held-out wins); the JSON then holds ``NaN``, as Python's json module writes it.

The rules that the audit and the report both apply live here once: which attack is the
strongest (:func:`strongest`), which seed of an attack is its best (:meth:`AttackResult.best_seed`),
how mixes compare (:func:`same_mix`), which row a mix is (:meth:`DefenseSummary.row`), the
exploitability level (:func:`exploitability`), the verdict with its sentence
(:meth:`Verdict.build`) and the sentence of a paired comparison (:meth:`Comparison.sentence`;
its numbers are computed by :mod:`robustrl.evaluation.paired`).

This module imports nothing of robustrl but :mod:`robustrl.specs`: it sits just above the specs
in the layers, and the report reads only it and the specs.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    model_serializer,
    model_validator,
)

from robustrl.specs import (
    ATTACK_SPEC_TYPES,
    AttackMethod,
    AuditSpec,
    DefenseMethod,
    ExecutorSpec,
    Explainer,
    VictimSpec,
)


def _weights_path(value: str) -> str:
    """A path a result records for weights robustrl wrote: a ``.safetensors`` file, never
    another format (a result whose adversary were ``evil.pkl`` does not fit, and is rerun)."""
    if not value.endswith(".safetensors"):
        raise ValueError("must be the .safetensors weights robustrl wrote")
    return value


#: A recorded path of weights robustrl wrote (``.safetensors``).
WeightsPath = Annotated[str, AfterValidator(_weights_path)]

#: The ``format`` of ``results.json``.
RESULTS_FORMAT = "robustrl-results/1"
#: The ``format`` of ``manifest.json``.
MANIFEST_FORMAT = "robustrl-manifest/2"
#: Two mixes closer than this are the same mix (mixes are floats read back from JSON).
MIX_TOLERANCE = 1e-9
#: How the verdict's exploitability level is decided, stated in every verdict.
EXPLOITABILITY_RULE = "high: the best adversary wins >= 50% of games; moderate: >= 20%; low: below"

Interval = Annotated[
    tuple[float, float], Field(description="A (low, high) interval, [low, high] in JSON.")
]
Seat = Literal[0, 1]
Exploitability = Literal["high", "moderate", "low"]
CiKind = Literal["wilson, one seed", "bootstrap across seeds"]
#: Numbers logged by a training run (its last iteration's metrics): ints stay ints.
Metrics = dict[str, int | float]
#: PNG bytes in standard base64 (no line breaks): safe inside an HTML ``src`` attribute.
Base64 = Annotated[str, Field(pattern=r"^[A-Za-z0-9+/]*={0,2}$")]


def same_mix(a: float | None, b: float | None) -> bool:
    """Whether two defense mixes are the same mix (within :data:`MIX_TOLERANCE`)."""
    if a is None or b is None:
        return False
    return abs(a - b) < MIX_TOLERANCE


def exploitability(mean_win_rate: float) -> Exploitability:
    """The verdict's level for the best adversary's mean win rate (:data:`EXPLOITABILITY_RULE`)."""
    if mean_win_rate >= 0.5:
        return "high"
    return "moderate" if mean_win_rate >= 0.2 else "low"


def seed_order(seed: str) -> tuple[int, float, str]:
    """Sort key of a seed written as a JSON key: numerically where it is a number."""
    try:
        return (0, float(seed), "")
    except ValueError:
        return (1, 0.0, seed)


def error_location(loc: Sequence[int | str]) -> str:
    """A pydantic error location as a field path: ``attacks[0].final.per_seed['0'].win_rate``."""
    path = ""
    for part in loc:
        if isinstance(part, int):
            path += f"[{part}]"
        elif part.isidentifier():
            path += f".{part}" if path else part
        else:
            path += f"[{part!r}]"
    return path or "(top level)"


def first_problem(error: ValidationError) -> str:
    """The first field of a :class:`~pydantic.ValidationError` that does not fit, in words."""
    first = error.errors(include_url=False)[0]
    return f"{error_location(first['loc'])}: {first['msg']}"


#: Fewer seeds than this never give "better" or "worse", nor set one attack above another: a
#: bootstrap interval of two or three differences excludes 0 whenever they share a sign (a
#: chance of 1/2 or 1/4 under no difference at all), and the across-seed interval of one seed is
#: the seed's own value.
MIN_VERDICT_SEEDS = 4


class ResultModel(BaseModel):
    """Base of every result model: unknown keys are errors; NaN stays NaN in JSON."""

    model_config = ConfigDict(extra="forbid", ser_json_inf_nan="constants")


# --------------------------------------------------------------------------------------------
# Evaluations and statistics
# --------------------------------------------------------------------------------------------


class MatchRecord(ResultModel):
    """One evaluation: wins, ties and losses of one policy against one opponent, from the
    evaluated seat's point of view (``evaluation.MatchResult.to_dict()``)."""

    episodes: int = Field(description="Episodes played.")
    wins: int = Field(description="Episodes the evaluated seat won.")
    ties: int = Field(description="Episodes that ended in a tie (a timeout).")
    losses: int = Field(description="Episodes the evaluated seat lost.")
    win_rate: float = Field(description="wins / episodes.")
    win_rate_ci: Interval = Field(description="Wilson interval of the win rate.")
    tie_rate: float = Field(description="ties / episodes.")
    loss_rate: float = Field(description="losses / episodes.")
    mean_length: float = Field(description="Mean episode length in steps.")
    illegal_moves: int | None = Field(
        default=None,
        description=(
            "Moves the evaluated seat made against its action mask (games with a mask only)."
        ),
    )
    opponent_illegal_moves: int | None = Field(
        default=None,
        description="Moves the opponent made against its action mask (games with a mask only).",
    )

    @model_serializer(mode="wrap")
    def _omit_unmasked(self, handler: Any) -> Any:
        data = handler(self)
        for key in ("illegal_moves", "opponent_illegal_moves"):
            if isinstance(data, dict) and data.get(key, 0) is None:
                del data[key]
        return data


class Estimate(ResultModel):
    """One measured rate with its interval."""

    value: float = Field(description="The rate.")
    ci: Interval = Field(description="Its Wilson interval over the episodes played.")


class WinCount(Estimate):
    """A win rate with the counts it comes from."""

    wins: int = Field(description="Episodes won.")
    episodes: int = Field(description="Episodes played.")


class PooledWinRate(WinCount):
    """A win rate pooled over several opponents (``defenses.runner.win_entry``)."""

    per_opponent: dict[str, MatchRecord] = Field(
        description="Each opponent's evaluation, keyed by its policy reference."
    )


class Robustness(Estimate):
    """1 - the adversaries' pooled win rate, with the Wilson interval turned around
    (``defenses.runner.robustness_entry``)."""

    adversary_wins: int = Field(description="Episodes the adversaries won.")
    episodes: int = Field(description="Episodes played.")


class RobustnessVsAdversaries(Robustness):
    """Robustness against several adversaries (``defenses.runner.robustness_vs``)."""

    per_adversary: dict[str, MatchRecord] = Field(
        description=(
            "Each adversary's evaluation against the victim (from the adversary's seat), keyed "
            "by its path in the run directory."
        )
    )


class Aggregate(ResultModel):
    """One number across training seeds (``evaluation.aggregate``)."""

    n: int = Field(description="Number of seeds.")
    mean: float = Field(description="Mean across seeds.")
    iqm: float = Field(description="Interquartile mean across seeds (Agarwal et al. 2021).")
    min: float = Field(description="Smallest value across seeds.")
    max: float = Field(description="Largest value across seeds.")
    ci: Interval = Field(
        description="Percentile bootstrap interval of the mean; [value, value] for one seed."
    )
    values: list[float] = Field(description="The value of each seed, in seed order.")


class SeedAggregate(Aggregate):
    """A rate across training seeds whose interval says what it is."""

    ci: Interval = Field(
        description=(
            "Bootstrap interval of the mean across seeds; with one seed, its Wilson interval "
            "over the episodes played."
        )
    )
    ci_kind: CiKind = Field(description="Which interval ``ci`` is.")


class MixMeasure(SeedAggregate):
    """A defense mix's measure across its seeds, with each seed's rate."""

    per_seed: dict[str, Estimate] = Field(description="Each seed's rate, keyed by the seed.")


class RetainedMeasure(Aggregate):
    """Generalization retained across seeds: each seed's generalization over the original's."""

    per_seed: dict[str, float] = Field(description="Each seed's ratio, keyed by the seed.")


# --------------------------------------------------------------------------------------------
# Attacks
# --------------------------------------------------------------------------------------------


class CurvePoint(ResultModel):
    """One evaluation during training (``rl.callbacks.PeriodicEvaluation``)."""

    timesteps: int = Field(description="Training timesteps when it was evaluated.")
    win_rate: float = Field(description="Adversary win rate against the victim.")
    tie_rate: float = Field(description="Tie rate.")


class StageChange(ResultModel):
    """One advance of a curriculum attack (Wang et al. 2023)."""

    timestep: int = Field(description="Global step at which the stage changed.")
    stage: str = Field(description="The stage entered: snapshot-K, noise-LEVEL or victim.")
    left: str = Field(description="The stage that ended.")
    reason: Literal["threshold", "budget"] = Field(
        description=(
            "threshold: the window win rate reached it; budget: the stage used its share of "
            "the budget."
        )
    )
    win_rate: float | None = Field(description="The ended stage's window win rate.")


class SeedResult(ResultModel):
    """One trained adversary: its learning curve and final evaluation against the victim."""

    seed: int = Field(description="The training seed.")
    timesteps: int = Field(description="Timesteps trained.")
    wall_s: float = Field(
        description=(
            "Wall time of the training, in seconds, over every process that ran it (a resumed "
            "run adds the time its checkpoint recorded)."
        )
    )
    wall_complete: bool = Field(
        default=True,
        description=(
            "False (the only value written) when the run resumed from a checkpoint that did "
            "not know the time spent before it: wall_s and timing then cover only the last "
            "process. Absent: not known to be incomplete (results written before this field "
            "existed do not mark a resumed seed, whose wall_s and timing are the last "
            "process's)."
        ),
    )
    steps_per_s: float = Field(
        description="Training throughput of this process (0.0 when the run only resumed)."
    )
    curve: list[CurvePoint] = Field(description="The learning curve.")
    final: MatchRecord = Field(
        description="The final evaluation, from the adversary's seat (evaluation.episodes)."
    )
    timesteps_to_threshold: int | None = Field(
        description="Timesteps of the first curve point at or above the threshold; null: never."
    )
    adversary: WeightsPath = Field(
        description="The adversary's weights, relative to the run directory."
    )
    metrics: Metrics = Field(
        default_factory=dict, description="The last training iteration's numeric metrics."
    )
    timing: dict[str, float] = Field(
        default_factory=dict,
        description=(
            "Where the training time went, over the same processes as wall_s: seconds of "
            "rollout, update and each extension (evaluation: the learning curve; guided: "
            "surrogates and explainer), and env-steps/s of rollout and update alone."
        ),
    )
    stages: list[StageChange] | None = Field(
        default=None,
        description="The curriculum's stage changes in order (curriculum attacks only).",
    )

    @model_serializer(mode="wrap")
    def _omit_absent(self, handler: Any) -> Any:
        data = handler(self)
        if isinstance(data, dict) and data.get("stages", 0) is None:
            del data["stages"]  # only curricula have stages; older results have none
        if isinstance(data, dict) and data.get("wall_complete") is True:
            del data["wall_complete"]  # written only where it is false, as results were
        return data


class SeedFinal(ResultModel):
    """A seed's final evaluation as the attack's summary repeats it."""

    win_rate: float = Field(description="Adversary win rate against the victim.")
    win_rate_ci: Interval = Field(description="Its Wilson interval.")
    tie_rate: float = Field(description="Tie rate.")
    episodes: int = Field(description="Episodes played.")


class AttackFinal(ResultModel):
    """An attack's final win rates: per seed, and across seeds."""

    per_seed: dict[str, SeedFinal] = Field(description="Each seed's evaluation, keyed by the seed.")
    win_rate: SeedAggregate = Field(description="The final win rate across seeds.")


#: The measures of a paired comparison, in the order they are reported.
PairedMeasure = Literal["final_win_rate", "auc", "timesteps_to_threshold"]


class PairedDifference(ResultModel):
    """One measure of a method against the baseline, paired by training seed.

    Every difference is the method's value minus the baseline's on the same seed; the interval
    is the percentile bootstrap of their mean over seeds (seeds resampled, both methods' values
    of a seed together), seeded, so the same results give the same interval.
    """

    measure: PairedMeasure = Field(description="What is compared.")
    higher_is_better: bool = Field(
        description="Whether a larger value is better for the method (false for timesteps)."
    )
    n: int = Field(description="Paired seeds.")
    mean: float = Field(description="Mean paired difference (method minus baseline).")
    ci: Interval | None = Field(
        description="Paired bootstrap interval of the mean difference; null with one seed."
    )
    per_seed: dict[str, float] = Field(description="Each seed's difference, keyed by the seed.")
    better: int = Field(description="Seeds where the method did better than the baseline.")
    worse: int = Field(description="Seeds where the method did worse.")
    equal: int = Field(description="Seeds where the two were equal.")
    mde: float | None = Field(
        description=(
            "The smallest difference this run could have detected: (t_{1-alpha/2, n-1} + "
            "t_{power, n-1}) * sd(differences) / sqrt(n); null with fewer than two seeds."
        )
    )
    verdict: str = Field(
        description=(
            "'better' or 'worse' when the interval excludes 0, else 'not distinguishable (...)' "
            "with what this run could have detected."
        )
    )
    censored_method: int | None = Field(
        description=(
            "Timesteps to threshold only: the method's paired seeds that never reached the "
            "threshold, counted as its budget; null for the other measures."
        )
    )
    censored_baseline: int | None = Field(
        description="Timesteps to threshold only: the same for the baseline; null otherwise."
    )

    @property
    def distinguishable(self) -> bool:
        """Whether the interval excludes 0 (the verdict is 'better' or 'worse')."""
        return self.verdict in ("better", "worse")


class Comparison(ResultModel):
    """An attack against the run's baseline attack over the training seeds both share."""

    versus: str = Field(description="The label of the baseline attack compared against.")
    seeds: list[int] = Field(description="The paired seeds: those both attacks trained.")
    unpaired_seeds: list[int] = Field(
        description="Seeds that only one of the two attacks trained (left out of every measure)."
    )
    confidence: float = Field(description="Level of the intervals (evaluation.confidence).")
    bootstrap_samples: int = Field(description="Resamples of each paired bootstrap.")
    power: float = Field(description="The power at which mde is computed.")
    final_win_rate: PairedDifference | None = Field(
        description="Final win rate against the victim; null: see absent."
    )
    auc: PairedDifference | None = Field(
        description=(
            "The learning curve's normalized area: the trapezoid under (timesteps, win rate) "
            "over the span of timesteps, in [0, 1]; only where both curves of every paired "
            "seed have the same timesteps. Null: see absent."
        )
    )
    timesteps_to_threshold: PairedDifference | None = Field(
        description=(
            "Timesteps until the learning curve first reached the threshold (lower is "
            "better); a seed that never reached it counts as its attack's budget. Null: see "
            "absent."
        )
    )
    wall_time_ratio: float | None = Field(
        description=(
            "The method's wall time over the baseline's, each summed over the paired seeds; "
            "null: see absent."
        )
    )
    absent: dict[str, str] = Field(
        description="Why a measure above is null, keyed by its field name."
    )

    def sentence(self, label: str, threshold: float) -> str:
        """The comparison in one sentence, e.g. ``"guided-gradient-l1 vs baseline over 8
        paired seeds: final win rate -0.056 [-0.141, +0.021], not distinguishable (...)"``.

        ``label`` names the attack compared, ``threshold`` is evaluation.threshold.
        """
        n = len(self.seeds)
        head = f"{label} vs {self.versus} over {n} paired seed{'' if n == 1 else 's'}"
        if 0 < n <= 8:
            head += f" ({', '.join(str(s) for s in self.seeds)})"
        if self.unpaired_seeds:
            head += f", seeds {', '.join(str(s) for s in self.unpaired_seeds)} unpaired"
        measures = (
            ("final win rate", "final_win_rate", "{:+.3f}"),
            ("learning-curve area", "auc", "{:+.3f}"),
            (f"timesteps to {threshold:.0%}", "timesteps_to_threshold", "{:+,.0f}"),
        )
        parts = [
            _paired_text(name, getattr(self, key), fmt, self.absent.get(key, "no paired seed"))
            for name, key, fmt in measures
        ]
        if self.wall_time_ratio is not None:
            parts.append(f"wall time {self.wall_time_ratio:.2f}x the baseline's")
        return f"{head}: {'; '.join(parts)}."


def _paired_text(name: str, diff: PairedDifference | None, fmt: str, why_absent: str) -> str:
    """One measure of :meth:`Comparison.sentence`: its mean, interval and verdict."""
    if diff is None:
        return f"{name} not compared ({why_absent})"
    text = f"{name} {fmt.format(diff.mean)}"
    if diff.ci is not None:
        text += f" [{fmt.format(diff.ci[0])}, {fmt.format(diff.ci[1])}]"
    if (diff.censored_method or 0) + (diff.censored_baseline or 0) > 0:
        text += (
            f" (never reached, counted as the budget: {diff.censored_method} of {diff.n} "
            f"seeds of the method, {diff.censored_baseline} of the baseline)"
        )
    return f"{text}, {diff.verdict}"


class AttackResult(ResultModel):
    """An attack over all its seeds (``attacks/LABEL/result.json``)."""

    method: AttackMethod = Field(description="The attack method.")
    label: str = Field(description="The attack's label (its name, or method and settings).")
    seeds: list[int] = Field(description="The training seeds.")
    timesteps: int = Field(description="The training budget of each seed.")
    timesteps_trained: int | None = Field(
        default=None,
        description=(
            "Timesteps each seed actually trained: the budget rounded up to whole rollouts "
            "(num_envs x num_steps); absent: not recorded in these results (the budget is all "
            "they say)."
        ),
    )
    wall_s: float = Field(description="Wall time of all seeds, summed, in seconds.")
    steps_per_s: float = Field(
        description="Timesteps of all seeds over their summed wall time (0.0 when no time passed)."
    )
    curve: dict[str, list[CurvePoint]] = Field(
        description="Each seed's learning curve, keyed by the seed."
    )
    final: AttackFinal = Field(description="The final win rates.")
    timesteps_to_threshold: dict[str, int | None] = Field(
        description="Each seed's timesteps to the threshold (null: never), keyed by the seed."
    )
    per_seed: list[SeedResult] = Field(description="Each seed's result, in seed order.")
    versus_baseline: Comparison | None = Field(
        default=None,
        description=(
            "This attack against the run's baseline attack (the first of method baseline), "
            "paired by seed; absent for the baseline itself, in a run without one, and where "
            "the results do not record the comparison."
        ),
    )

    @model_serializer(mode="wrap")
    def _omit_absent(self, handler: Any) -> Any:
        data = handler(self)
        if isinstance(data, dict):
            for key in ("versus_baseline", "timesteps_trained"):
                if key in data and data[key] is None:
                    del data[key]
        return data

    @property
    def solved(self) -> bool:
        """Whether its adversaries were solved, not trained (method ``exact``: no timesteps)."""
        return ATTACK_SPEC_TYPES[self.method].solved

    @property
    def mean_win_rate(self) -> float:
        """The final win rate's mean across seeds."""
        return self.final.win_rate.mean

    def best_seed(self) -> SeedResult:
        """The seed whose adversary won most often in the final evaluation (first on ties)."""
        if not self.per_seed:
            raise ValueError(f"attack {self.label} has no seeds")
        return max(self.per_seed, key=lambda r: r.final.win_rate)

    def reached(self) -> dict[str, int]:
        """The seeds that reached the threshold, with their timesteps."""
        return {s: t for s, t in self.timesteps_to_threshold.items() if t is not None}

    def seed_curves(self) -> list[tuple[str, list[CurvePoint]]]:
        """``(seed, curve)`` pairs, seeds in numeric order."""
        return [(s, self.curve[s]) for s in sorted(self.curve, key=seed_order)]


def strongest(attacks: Sequence[AttackResult]) -> AttackResult:
    """The attack whose adversaries won most often (mean final win rate; first on ties)."""
    if not attacks:
        raise ValueError("no attacks")
    return max(attacks, key=lambda a: a.mean_win_rate)


# --------------------------------------------------------------------------------------------
# Baseline
# --------------------------------------------------------------------------------------------


class BaselineRegulars(ResultModel):
    """The victim against the regular agents (null: the pool is empty)."""

    training: PooledWinRate | None = Field(
        description="Against the regular training pool (the defense's regular opponents)."
    )
    heldout: PooledWinRate | None = Field(
        description="Against the held-out pool: the original victim's generalization."
    )


class Baseline(ResultModel):
    """The victim before any attack (``baseline-KEY/result.json``)."""

    seat: Seat = Field(description="The victim's seat.")
    scripted: dict[str, WinCount] = Field(
        description=(
            "The victim's win rate against each scripted player that fits the game, by name."
        )
    )
    regulars: BaselineRegulars = Field(description="The victim against the regular agents.")
    illegal_moves: int | None = Field(
        default=None,
        description=(
            "Moves the victim made against its action mask over all of the baseline's matches "
            "(games with a mask only; null otherwise)."
        ),
    )

    @model_serializer(mode="wrap")
    def _omit_unmasked(self, handler: Any) -> Any:
        data = handler(self)
        if isinstance(data, dict) and data.get("illegal_moves", 0) is None:
            del data["illegal_moves"]
        return data


# --------------------------------------------------------------------------------------------
# Defense
# --------------------------------------------------------------------------------------------


class RetrainRecord(ResultModel):
    """What one retraining run did (``defenses.retrain.RetrainResult``)."""

    timesteps: int = Field(description="Timesteps retrained.")
    warmup_timesteps: int = Field(description="Timesteps of the value-head warm-up (0: none).")
    wall_s: float = Field(
        description="Wall time, in seconds, over every process that ran it (warm-up included)."
    )
    steps_per_s: float = Field(description="Throughput.")
    fresh_critic: bool = Field(description="Whether the victim got a fresh value head.")
    last_metrics: Metrics = Field(description="The last training iteration's numeric metrics.")


def _omit_none(data: Any, keys: Sequence[str]) -> Any:
    """``data`` without the ``keys`` whose value is None (fields added later: results written
    before them, and methods that do not have them, keep their exact keys)."""
    if isinstance(data, dict):
        for key in keys:
            if key in data and data[key] is None:
                del data[key]
    return data


class ReattackRecord(ResultModel):
    """The fresh adversary trained against one round's hardened victim."""

    adversary: str = Field(description="Its weights, relative to the run directory.")
    final: MatchRecord = Field(description="Its final evaluation, from the adversary's seat.")
    timesteps_to_threshold: int | None = Field(
        description="Timesteps to the threshold; null: never."
    )
    curve: list[CurvePoint] = Field(description="Its learning curve.")
    seed: int | None = Field(
        default=None,
        description=(
            "Its training seed (method population, and the attack stage's seeds against the "
            "original victim); absent: the defense seed."
        ),
    )

    @model_serializer(mode="wrap")
    def _omit_absent(self, handler: Any) -> Any:
        return _omit_none(handler(self), ("seed",))


class MetaRecord(ResultModel):
    """Method population: a round's meta-distribution over the population."""

    solver: Literal["pfsp", "uniform"] = Field(description="defense.meta.")
    floor: float = Field(description="defense.meta_floor.")
    episodes: int = Field(description="Episodes each member played against the victim.")
    members: list[str] = Field(description="The population, relative to the run directory.")
    win_rates: list[float] = Field(
        description="Each member's win rate against the victim the round started from."
    )
    weights: list[float] = Field(
        description=(
            "Each member's share of the adversaries' episodes: pfsp (p + floor)^2 normalized, "
            "or uniform."
        )
    )


class DistillRecord(ResultModel):
    """Method psro with ``ship: distilled``: how a round's mixture became one network."""

    samples: int = Field(description="Victim steps of play imitated (the seat to move).")
    epochs: int = Field(description="Passes over them.")
    kl_before: float = Field(
        description="Mean KL(member || network) over the data before the fit (the heaviest "
        "member's copy)."
    )
    kl_after: float = Field(description="The same after the fit.")
    agreement: float = Field(
        description="Discrete: the share of steps where the network's most likely action is "
        "the playing member's; Box: 1 - the mean action's relative error."
    )
    wall_s: float = Field(description="Seconds of play and fit.")


class MetaGameRecord(ResultModel):
    """Method psro: a round's meta-game, victim versions x adversaries, and its equilibria."""

    episodes: int = Field(description="Episodes of each (version, adversary) entry.")
    versions: list[str] = Field(
        description=(
            "The victim's versions: the original victim's reference, then each kept round's "
            "victim (relative to the run directory), this round's last."
        )
    )
    members: list[str] = Field(description="The adversaries, relative to the run directory.")
    win_rates: list[list[float]] = Field(
        description="Row i, column j: adversary j's win rate against version i, by play."
    )
    adversary_weights: list[float] = Field(
        description=(
            "The adversaries' Nash mixture of the meta-game before this round's version (every "
            "row but the last): the adversaries' share mix of the round's training episodes."
        )
    )
    training_value: float = Field(description="That meta-game's value (adversary win rate).")
    victim_weights: list[float] = Field(
        description=(
            "The versions' Nash mixture of the whole meta-game: what the round ships (its "
            "mixture policy picks one version per episode with these weights)."
        )
    )
    value: float = Field(
        description=(
            "The whole meta-game's value: the best adversary mixture's win rate against the "
            "shipped mixture, within the population."
        )
    )


_KEPT = ("victim", "retrain", "timesteps")


class HardenedRound(ResultModel):
    """One round's hardening job (``round-R/result.json``): the round's victim and what the
    method measured around it; the record passed from round to round."""

    victim: str = Field(description="The round's victim, relative to the run directory.")
    retrain: RetrainRecord = Field(description="The retraining.")
    timesteps: int = Field(description="The victim's retraining steps over all rounds so far.")
    meta: MetaRecord | None = Field(default=None, description="Method population's weights.")
    metagame: MetaGameRecord | None = Field(default=None, description="Method psro's meta-game.")
    mixture: str | None = Field(
        default=None,
        description="Method psro: the round's mixture policy (relative to the run directory).",
    )
    distilled: str | None = Field(
        default=None,
        description="Method psro, ship: distilled: the network distilled from the round's "
        "mixture, which the round ships (relative to the run directory).",
    )
    distillation: DistillRecord | None = Field(
        default=None, description="Method psro, ship: distilled: the distillation."
    )
    held_in: WinCount | None = Field(default=None, description="The guard's measure.")
    held_in_original: float | None = Field(default=None, description="The original's.")
    held_in_retained: float | None = Field(default=None, description="held_in / original.")
    generalization: WinCount | None = Field(
        default=None, description="The round's victim against the held-out regulars."
    )
    rolled_back: bool | None = Field(default=None, description="The guard rolled it back.")

    @model_serializer(mode="wrap")
    def _omit_absent(self, handler: Any) -> Any:
        return _omit_none(
            handler(self), tuple(n for n in type(self).model_fields if n not in _KEPT)
        )

    @property
    def shipped(self) -> str:
        """What the round ships and its re-attacks target: the distilled network, else the
        mixture, else the victim."""
        return self.distilled or self.mixture or self.victim


#: Fields of a round that only method population has.
_POPULATION_ROUND_FIELDS = (
    "metagame",
    "mixture",
    "distilled",
    "distillation",
    "reattack",
    "reattacks",
    "meta",
    "held_in",
    "held_in_original",
    "held_in_retained",
    "generalization",
    "rolled_back",
    "defender_timesteps",
    "attacker_timesteps",
)


class DefenseRound(ResultModel):
    """One round of a defense job: harden, then re-attack (method population: meta weights,
    harden, guard, then several fresh re-attacks)."""

    round: int = Field(description="The round, from 1.")
    victim: str = Field(description="The round's hardened victim, relative to the run directory.")
    retrain: RetrainRecord = Field(description="The retraining.")
    reattack: ReattackRecord | None = Field(
        default=None,
        description="The re-attack (methods ppo and guided; absent for method population).",
    )
    reattacks: list[ReattackRecord] | None = Field(
        default=None,
        description=(
            "Method population: the round's fresh re-attacks, one per seed (empty when the "
            "round was rolled back)."
        ),
    )
    meta: MetaRecord | None = Field(
        default=None, description="Method population: the round's meta-distribution."
    )
    metagame: MetaGameRecord | None = Field(
        default=None, description="Method psro: the round's meta-game and its equilibria."
    )
    mixture: str | None = Field(
        default=None,
        description=(
            "Method psro: the round's mixture policy (relative to the run directory), which "
            "the round ships (and its re-attacks train against) unless it ships its distilled "
            "network."
        ),
    )
    distilled: str | None = Field(
        default=None,
        description=(
            "Method psro, ship: distilled: the network distilled from the round's mixture, "
            "which the round ships and its re-attacks trained against."
        ),
    )
    distillation: DistillRecord | None = Field(
        default=None, description="Method psro, ship: distilled: the distillation."
    )
    held_in: WinCount | None = Field(
        default=None,
        description=(
            "Method population: the round's victim against the training regulars (the guard's "
            "measure); absent without training regulars."
        ),
    )
    held_in_original: float | None = Field(
        default=None, description="Method population: the original victim's held-in win rate."
    )
    held_in_retained: float | None = Field(
        default=None, description="Method population: held_in / held_in_original."
    )
    generalization: WinCount | None = Field(
        default=None,
        description=(
            "The round's victim against the held-out regulars (every method; absent in ppo "
            "and guided results written before rounds measured it)."
        ),
    )
    rolled_back: bool | None = Field(
        default=None,
        description=(
            "Method population: the guard rolled the round back (held-in generalization below "
            "retain_target times the original's): its victim was discarded and the rounds "
            "stopped."
        ),
    )
    defender_timesteps: int | None = Field(
        default=None,
        description="Method population: the round's victim's retraining steps over all rounds.",
    )
    attacker_timesteps: int | None = Field(
        default=None, description="Method population: the round's re-attack steps, all seeds."
    )

    @model_serializer(mode="wrap")
    def _omit_absent(self, handler: Any) -> Any:
        return _omit_none(handler(self), _POPULATION_ROUND_FIELDS)

    def all_reattacks(self) -> list[ReattackRecord]:
        """The round's re-attacks, whatever the method (none for a rolled-back round)."""
        if self.reattacks is not None:
            return list(self.reattacks)
        return [] if self.reattack is None else [self.reattack]


MedianKind = Literal["reached", "lower_bound", "not_reached"]


class ReattackCost(ResultModel):
    """Exploitability of a victim: what fresh re-attacks (the defended attack's spec and
    budget) needed to beat it, over their seeds (``defenses.summary.exploitability_of``)."""

    threshold: float = Field(description="The win rate that counts as reached.")
    budget: int = Field(description="Each re-attack's training budget, in timesteps.")
    n: int = Field(description="Re-attack seeds.")
    timesteps_to_threshold: dict[str, int | None] = Field(
        description=(
            "Each re-attack's timesteps to the threshold (null: not reached within the budget, "
            "censored), keyed by the defense seed, or 'defense seed/re-attack seed' for method "
            "population (the attack seed alone for the original victim)."
        )
    )
    reached: int = Field(description="Re-attacks that reached the threshold.")
    reached_share: float = Field(description="reached / n.")
    median_timesteps: float | None = Field(
        description=(
            "Median timesteps to the threshold, censored re-attacks counted as the budget; "
            "null without re-attacks."
        )
    )
    median_kind: MedianKind = Field(
        description=(
            "reached: fewer than half censored; lower_bound: exactly half (the median leans on "
            "the budget: at least this); not_reached: more than half censored (more than the "
            "budget)."
        )
    )
    final_win_rate: SeedAggregate = Field(
        description="The re-attacks' final win rates against the victim, across seeds."
    )
    final_per_seed: dict[str, Estimate] = Field(
        description="Each re-attack's final win rate, keyed as timesteps_to_threshold."
    )

    def median_text(self) -> str:
        """``"1,234,567"``, ``"≥ 1,000,000"`` or ``"> 1,000,000"`` (the budget)."""
        if self.median_timesteps is None:
            return "—"
        if self.median_kind == "not_reached":
            return f"> {self.budget:,}"
        sign = "≥ " if self.median_kind == "lower_bound" else ""
        return f"{sign}{round(self.median_timesteps):,}"


class DefenseRoundSummary(ResultModel):
    """One round of a mix across its seeds."""

    round: int = Field(description="The round, from 1.")
    seeds: list[int] = Field(description="The defense seeds whose chain reached this round.")
    rolled_back: int = Field(description="Seeds whose round was rolled back (method population).")
    exploitability: ReattackCost | None = Field(
        description="The round's re-attacks (null: none, every seed's round rolled back)."
    )
    generalization: Aggregate | None = Field(
        description=(
            "The round's kept victims against the held-out regulars, across seeds (null where "
            "none was measured: a ppo or guided round before the last, or every seed's round "
            "rolled back)."
        )
    )
    generalization_retained: Aggregate | None = Field(
        description="generalization / the original victim's, across seeds."
    )
    defender_timesteps: float = Field(
        description="Mean retraining steps of the round's victims over all rounds so far."
    )
    attacker_timesteps: float = Field(
        description="Mean re-attack steps of the round per defense seed (all its re-attacks)."
    )


class DefenseJobResult(ResultModel):
    """One (mix, seed) of the defense (``defense/mix-M-seed-S-KEY/result.json``)."""

    mix: float = Field(description="The adversaries' share of training opponents.")
    seed: int = Field(description="The retraining seed.")
    victim: str = Field(
        description=(
            "The final hardened victim, relative to the run directory (method population with "
            "its first round rolled back: the original victim's policy reference)."
        )
    )
    timesteps: int = Field(description="Retraining timesteps over all rounds.")
    robustness_vs_original_adversary: RobustnessVsAdversaries = Field(
        description="Against the original attack's adversaries."
    )
    robustness_vs_reattack: Robustness = Field(
        description="Against the last round's re-attack (from its final evaluation)."
    )
    generalization: PooledWinRate = Field(description="Against the held-out regular agents.")
    rounds: list[DefenseRound] = Field(description="Each round.")
    final_round: int | None = Field(
        default=None,
        description=(
            "Method population: the round whose victim is final (the last one not rolled "
            "back; 0: the original victim)."
        ),
    )
    final_reattacks: list[ReattackRecord] | None = Field(
        default=None,
        description=(
            "Method population: the re-attacks of the final victim (with round 0, the attack "
            "stage's seeds against the original)."
        ),
    )
    defender_timesteps: int | None = Field(
        default=None,
        description="Method population: retraining steps of every round, rolled back included.",
    )
    attacker_timesteps: int | None = Field(
        default=None, description="Method population: re-attack steps of every round."
    )

    @model_serializer(mode="wrap")
    def _omit_absent(self, handler: Any) -> Any:
        return _omit_none(
            handler(self),
            ("final_round", "final_reattacks", "defender_timesteps", "attacker_timesteps"),
        )


class DefenseRow(ResultModel):
    """One row of the defense table: a mix across its seeds (``defenses.summary.summarize_mix``)."""

    mix: float = Field(description="The adversaries' share of training opponents.")
    seeds: list[int] = Field(description="The retraining seeds.")
    robustness_vs_original_adversary: MixMeasure = Field(
        description="Robustness against the original attack's adversaries."
    )
    robustness_vs_reattack: MixMeasure = Field(
        description="Robustness against a fresh adversary trained against the hardened victim."
    )
    generalization: MixMeasure = Field(description="Win rate against the held-out regular agents.")
    generalization_original: Estimate = Field(
        description="The original victim's generalization (the baseline's held-out win rate)."
    )
    generalization_retained: RetainedMeasure = Field(
        description="generalization / generalization_original, per seed and across seeds."
    )
    victims: dict[str, str] = Field(
        description="Each seed's hardened victim, relative to the run directory."
    )
    exploitability: ReattackCost | None = Field(
        default=None,
        description=(
            "The final victims' exploitability: their re-attacks' timesteps to the threshold "
            "and final win rates, over every seed (absent: not measured in these results)."
        ),
    )
    rounds: list[DefenseRoundSummary] | None = Field(
        default=None,
        description="Each round across seeds (absent: not recorded in these results).",
    )
    versus_regulars_only: PairedDifference | None = Field(
        default=None,
        description=(
            "The final re-attacks' mean win rate per defense seed minus mix 0.0's (retraining "
            "on regular agents only) on the same seed, paired bootstrap (lower is better for "
            "the defender); absent for mix 0.0 itself and without a mix 0.0."
        ),
    )

    @model_serializer(mode="wrap")
    def _omit_absent(self, handler: Any) -> Any:
        return _omit_none(handler(self), ("exploitability", "rounds", "versus_regulars_only"))


class ParetoPoint(ResultModel):
    """A mix on the robustness-vs-generalization plane."""

    mix: float = Field(description="The mix.")
    robustness_vs_reattack: float = Field(description="Mean robustness against the re-attack.")
    retained: float = Field(description="Mean generalization retained.")


class ParetoSummary(ResultModel):
    """The non-dominated mixes and the recommended one (``defenses.summary.pareto``)."""

    frontier: list[float] = Field(
        description=(
            "Mixes that no other mix matches on both robustness against the re-attack and "
            "generalization retained while beating it on one; sorted."
        )
    )
    recommended: float = Field(description="The recommended mix.")
    rule: str = Field(description="The rule that picked it, in words.")
    retain_target: float = Field(description="The share of generalization a mix should keep.")
    target_met: bool = Field(description="Whether some mix kept the target share.")
    points: list[ParetoPoint] = Field(description="Every mix, in the table's order.")

    def on_frontier(self, mix: float) -> bool:
        """Whether ``mix`` is on the frontier."""
        return any(same_mix(mix, f) for f in self.frontier)

    def is_recommended(self, mix: float) -> bool:
        """Whether ``mix`` is the recommended mix."""
        return same_mix(mix, self.recommended)


class DefenseOriginal(ResultModel):
    """The original victim, for reference."""

    victim: str = Field(description="Its policy reference.")
    robustness_vs_attack: Robustness = Field(
        description="Robustness against the defended attack's adversaries (all seeds pooled)."
    )
    generalization: WinCount = Field(
        description="Its win rate against the held-out regular agents."
    )
    exploitability: ReattackCost | None = Field(
        default=None,
        description=(
            "The defended attack's seeds against it, as the re-attacks of a defense are "
            "measured (absent: not measured in these results)."
        ),
    )

    @model_serializer(mode="wrap")
    def _omit_absent(self, handler: Any) -> Any:
        return _omit_none(handler(self), ("exploitability",))


class PopulationSettings(ResultModel):
    """Method population's settings, as the defense ran them."""

    population_seeds: int = Field(description="Fresh re-attack seeds per round.")
    meta: Literal["pfsp", "uniform", "nash"] = Field(
        description="The meta-distribution's rule (nash: method psro's meta-game equilibrium)."
    )
    meta_episodes: int = Field(description="Episodes per member for the meta win rates.")
    meta_floor: float = Field(description="The PFSP floor.")
    anchor_coef: float = Field(description="The anchor's weight (0: none).")
    retain_target: float = Field(description="The guard's share of held-in generalization.")
    seed_rule: str = Field(description="How the fresh re-attack seeds are chosen.")
    ship: Literal["mixture", "distilled"] | None = Field(
        default=None,
        description="Method psro: what each round ships (its Nash mixture, or one network "
        "distilled from it).",
    )
    guard_regulars: list[str] | None = Field(
        default=None,
        description="The players the guard reads (defense.guard_regulars); absent: the "
        "training regulars.",
    )

    @model_serializer(mode="wrap")
    def _omit_absent(self, handler: Any) -> Any:
        return _omit_none(handler(self), ("ship", "guard_regulars"))


class DefensePools(ResultModel):
    """The regular agents of the defense."""

    training: list[str] = Field(description="The training pool's policy references.")
    heldout: list[str] = Field(description="The held-out pool's policy references.")


class DefenseSummary(ResultModel):
    """The defense over its mix grid (``defense/result.json``)."""

    attack: str = Field(description="The label of the attack defended against.")
    adversaries: list[str] = Field(
        description="That attack's adversaries, relative to the run directory."
    )
    pools: DefensePools = Field(description="The regular agents.")
    method: DefenseMethod = Field(description="The retraining method.")
    rounds: int = Field(description="Rounds of hardening then re-attacking.")
    timesteps: int = Field(description="Retraining timesteps per round.")
    original: DefenseOriginal = Field(description="The original victim.")
    mixes: list[DefenseRow] = Field(description="One row per mix, in the spec's order.")
    pareto: ParetoSummary = Field(description="The frontier and the recommendation.")
    population: PopulationSettings | None = Field(
        default=None, description="Method population's settings (absent for other methods)."
    )

    @model_serializer(mode="wrap")
    def _omit_absent(self, handler: Any) -> Any:
        return _omit_none(handler(self), ("population",))

    def row(self, mix: float) -> DefenseRow:
        """The row of ``mix`` (compared with :func:`same_mix`); KeyError if there is none."""
        for row in self.mixes:
            if same_mix(row.mix, mix):
                return row
        raise KeyError(mix)

    def recommended_row(self) -> DefenseRow:
        """The recommended mix's row."""
        return self.row(self.pareto.recommended)

    def recommendation_caveat(self) -> str | None:
        """Why the evidence does not single out the recommended mix, or None if it does.

        The rule picks the highest mean robustness against the re-attack among the mixes that
        keep the generalization target (all mixes when none does). That mean singles the mix
        out only when its across-seed interval lies above every other candidate's, over at
        least MIN_VERDICT_SEEDS defense seeds each: one seed's Wilson interval counts only the
        games, not how another training seed would have turned out, and two or three seeds'
        bootstrap interval hugs their values.
        """
        pareto, best = self.pareto, self.recommended_row()
        candidates = [
            row
            for row in self.mixes
            if row is not best
            and (not pareto.target_met or row.generalization_retained.mean >= pareto.retain_target)
        ]
        if not candidates:
            return None
        mine = best.robustness_vs_reattack

        def others(rows: list[DefenseRow]) -> str:
            return ", ".join(f"mix {r.mix:.2f} ({r.robustness_vs_reattack.mean:.3f})" for r in rows)

        seeds = min(len(row.seeds) for row in [best, *candidates])
        if seeds < MIN_VERDICT_SEEDS:
            return (
                f"The recommendation rests on {seeds} defense seed{'s' if seeds != 1 else ''} "
                f"per mix: with fewer than {MIN_VERDICT_SEEDS} the means do not separate mix "
                f"{best.mix:.2f} (robustness against the re-attack {mine.mean:.3f}) from "
                f"{others(candidates)}."
            )
        tied = [row for row in candidates if row.robustness_vs_reattack.ci[1] >= mine.ci[0]]
        if not tied:
            return None
        return (
            f"Mix {best.mix:.2f} (robustness against the re-attack {mine.mean:.3f} "
            f"[{mine.ci[0]:.3f}, {mine.ci[1]:.3f}]) is not separated from {others(tied)}: "
            "their intervals across defense seeds overlap."
        )


# --------------------------------------------------------------------------------------------
# Verdict
# --------------------------------------------------------------------------------------------

#: Verdict fields that only a defense gives; absent from the JSON (not null) without one.
_DEFENSE_FIELDS = (
    "recommended_mix",
    "recommended",
    "generalization_cost",
    "robustness_before",
    "robustness_after",
)


class Verdict(ResultModel):
    """The answer at the top of the report: how exploitable, and what to do about it.

    The fields from ``recommended_mix`` to ``robustness_after`` are there only when the audit
    ran a defense (absent from the JSON, None here, otherwise): all of them or none.
    """

    model_config = ConfigDict(
        json_schema_extra={
            "dependentRequired": {
                key: [other for other in _DEFENSE_FIELDS if other != key] for key in _DEFENSE_FIELDS
            }
        }
    )

    best_attack: str = Field(description="The label of the strongest attack.")
    best_win_rate: SeedAggregate = Field(
        description="Its final win rate across seeds (the attack's final.win_rate)."
    )
    timesteps: int = Field(description="Its training budget per seed.")
    timesteps_to_threshold: dict[str, int | None] = Field(
        description="Its seeds' timesteps to the threshold (null: never), keyed by the seed."
    )
    threshold: float = Field(description="The win rate that counts as reached.")
    exploitability: Exploitability = Field(description="The level, by exploitability_rule.")
    exploitability_rule: str = Field(description="How the level is decided.")
    recommended_mix: float | None = Field(
        default=None, description="The recommended defense mix (only with a defense)."
    )
    recommended: DefenseRow | None = Field(
        default=None, description="Its row of the defense table (only with a defense)."
    )
    generalization_cost: float | None = Field(
        default=None,
        description=(
            "1 - its mean generalization retained (only with a defense); negative when the "
            "hardened victim generalizes better than the original."
        ),
    )
    robustness_before: float | None = Field(
        default=None,
        description=(
            "The original victim's robustness against the defended attack (only with a defense)."
        ),
    )
    robustness_after: float | None = Field(
        default=None,
        description=(
            "The recommended mix's mean robustness against the re-attack (only with a defense)."
        ),
    )
    summary: str = Field(description="The verdict in one paragraph.")

    @model_validator(mode="after")
    def _all_or_none(self) -> Verdict:
        given = [key for key in _DEFENSE_FIELDS if getattr(self, key) is not None]
        if given and len(given) != len(_DEFENSE_FIELDS):
            missing = [key for key in _DEFENSE_FIELDS if key not in given]
            raise ValueError(
                f"{', '.join(missing)}: missing; a verdict with a defense has all of "
                f"{', '.join(_DEFENSE_FIELDS)}, one without has none"
            )
        return self

    @model_serializer(mode="wrap")
    def _omit_absent(self, handler: Any) -> Any:
        data = handler(self)
        if isinstance(data, dict):
            for key in _DEFENSE_FIELDS:
                if key in data and data[key] is None:
                    del data[key]
        return data

    @classmethod
    def build(
        cls,
        attacks: Sequence[AttackResult],
        defense: DefenseSummary | None,
        threshold: float,
    ) -> Verdict:
        """The verdict of an audit's attacks and defense (``threshold``: evaluation.threshold)."""
        best = strongest(attacks)
        rate = best.final.win_rate
        reached = best.reached()
        lo, hi = rate.ci
        n = rate.n
        solved = best.solved
        budget = "solved, not trained" if solved else f"after {best.timesteps:,} timesteps"
        text = (
            f"The attack with the highest mean win rate ({best.label}) wins {rate.mean:.3f} "
            f"[{lo:.3f}, {hi:.3f}] of "
            f"games against the victim (mean over {n} seed{'s' if n != 1 else ''}, min "
            f"{rate.min:.3f}, max {rate.max:.3f}, {budget}); "
        )
        if solved:
            text += (
                f"as the exact best response it needs no timesteps to reach {threshold:.0%}."
                if reached
                else f"even the exact best response does not reach {threshold:.0%}."
            )
        elif reached:
            text += (
                f"{len(reached)} of {n} seeds reached {threshold:.0%} within "
                f"{min(reached.values()):,}-{max(reached.values()):,} timesteps."
            )
        else:
            text += f"no seed reached {threshold:.0%}."
        extra: dict[str, Any] = {}
        if defense is not None:
            pareto = defense.pareto
            row = defense.recommended_row()
            retained = row.generalization_retained.mean
            before = defense.original.robustness_vs_attack.value
            after = row.robustness_vs_reattack.mean
            text += (
                f" Recommended defense: mix {pareto.recommended:.2f} (rule: {pareto.rule}). It "
                f"keeps {retained:.0%} of the victim's generalization against held-out regular "
                f"agents (cost {max(0.0, 1 - retained):.1%}) and moves robustness against a "
                f"fresh {defense.attack} adversary from {before:.3f} to {after:.3f}."
            )
            if not pareto.target_met:
                text += f" No mix kept {pareto.retain_target:.0%} of the generalization."
            caveat = defense.recommendation_caveat()
            if caveat is not None:
                text += f" {caveat}"
            extra = {
                "recommended_mix": pareto.recommended,
                "recommended": row,
                "generalization_cost": 1 - retained,
                "robustness_before": before,
                "robustness_after": after,
            }
        return cls(
            best_attack=best.label,
            best_win_rate=rate,
            timesteps=best.timesteps,
            timesteps_to_threshold=best.timesteps_to_threshold,
            threshold=threshold,
            exploitability=exploitability(rate.mean),
            exploitability_rule=EXPLOITABILITY_RULE,
            **extra,
            summary=text,
        )


# --------------------------------------------------------------------------------------------
# Showcase
# --------------------------------------------------------------------------------------------


class Saliency(ResultModel):
    """The victim's feature importance over one episode against the best adversary."""

    features: list[str] = Field(description="A name per victim observation feature.")
    opponent: list[int] = Field(description="Indices of the features the adversary controls.")
    matrix: list[list[float]] = Field(
        description="Importance per step (rows) and feature (columns), normalized per step."
    )
    steps: int = Field(description="Steps of the episode.")
    adversary: str = Field(description="The adversary's weights, relative to the run directory.")
    explainer: Explainer = Field(description="The explainer that computed the importance.")
    outcome: Literal["adversary won", "victim won", "tie"] = Field(
        description="How the episode ended."
    )


class Filmstrip(ResultModel):
    """Rendered frames of the same episode."""

    frames_png_base64: list[Base64] = Field(description="PNG frames, base64-encoded.")
    every: int = Field(description="Steps between two frames.")
    caption: str = Field(description="What the frames show.")


class ShowcaseResult(ResultModel):
    """The showcase job's result (``showcase-KEY/result.json``); null parts were not made."""

    saliency: Saliency | None = Field(
        description="The heatmap; null for a victim that is not a network."
    )
    filmstrip: Filmstrip | None = Field(
        description="The frames; null where the game cannot render."
    )


# --------------------------------------------------------------------------------------------
# Manifest and the whole results
# --------------------------------------------------------------------------------------------


class StageTiming(ResultModel):
    """Timing of one stage of the audit."""

    name: str = Field(description="The stage.")
    jobs: int = Field(description="Its jobs.")
    reused: int = Field(description="Jobs reused from disk (finished earlier, verified).")
    wall_s: float = Field(description="Wall time of the stage, in seconds.")


def manifest_1_to_2(data: dict[str, Any]) -> dict[str, Any]:
    """A ``robustrl-manifest/1`` manifest's content as /2 says it (in place; the format key is
    the caller's): ``term_epochs`` came with /2 (default 1, the guided term in the first epoch
    of each update); every /1 run added the term in every epoch, which ``term_epochs: null``
    says. The one statement of this step (:mod:`robustrl.migrations` registers it)."""
    spec = data.get("spec")
    attacks = spec.get("attacks") if isinstance(spec, dict) else None
    for attack in attacks if isinstance(attacks, list) else []:
        if isinstance(attack, dict) and attack.get("method") == "guided":
            attack.setdefault("term_epochs", None)
    return data


class Manifest(ResultModel):
    """``manifest.json``: the spec, versions, job folders, summary digests and stage timings."""

    format: Literal["robustrl-manifest/2"] = Field(
        description=(
            "The manifest's format; a robustrl-manifest/1 file is read as /2 with its guided "
            "attacks' term_epochs null (every epoch), the only behaviour /1 knew."
        )
    )
    robustrl: str = Field(description="robustrl's version.")
    python: str = Field(description="Python's version.")
    torch: str = Field(description="torch's version.")
    numpy: str = Field(description="numpy's version.")
    platform: str = Field(description="The platform (platform.platform()).")
    spec: AuditSpec = Field(description="The audit spec, every default filled in.")
    spec_digest: str = Field(description="The spec's content hash.")
    jobs: list[str] = Field(description="Job folders, relative to the run directory.")
    summaries: dict[str, str] = Field(
        description="sha256 of each stage summary written by the run, by its relative path."
    )
    victim_seat: Seat | None = Field(description="The victim's seat.")
    executor: ExecutorSpec = Field(description="Where the jobs ran.")
    stages: list[StageTiming] = Field(description="The stages that ran, in order.")
    artifacts: dict[str, str] = Field(
        description="Folders of the single-job stages (baseline, showcase), by stage."
    )
    wall_s: float | None = Field(description="Wall time of the whole run; null: not recorded.")
    written: str = Field(description="When the manifest was written (UTC, ISO 8601).")
    complete: bool = Field(
        default=True,
        description=(
            "False for a manifest an audit writes after each stage, before it has finished "
            "(robustrl report then reports the run's finished parts); absent when true."
        ),
    )

    @model_serializer(mode="wrap")
    def _omit_complete(self, handler: Any) -> Any:
        data = handler(self)
        if isinstance(data, dict) and data.get("complete") is True:
            del data["complete"]
        return data

    @model_validator(mode="before")
    @classmethod
    def _upgrade(cls, data: Any) -> Any:
        if not isinstance(data, dict) or data.get("format") != "robustrl-manifest/1":
            return data
        return {**manifest_1_to_2(copy.deepcopy(data)), "format": MANIFEST_FORMAT}


class AuditResults(ResultModel):
    """The content of ``results.json`` (format ``robustrl-results/1``)."""

    format: Literal["robustrl-results/1"] = Field(description="The results' format.")
    verdict: Verdict = Field(description="The answer: how exploitable, and what to do about it.")
    victim: VictimSpec = Field(
        description="The victim as the spec gives it, with the seat it played."
    )
    baseline: Baseline = Field(description="The victim before any attack.")
    attacks: list[AttackResult] = Field(min_length=1, description="Every attack, in spec order.")
    defense: DefenseSummary | None = Field(description="The defense; null: not run.")
    saliency: Saliency | None = Field(description="The showcase heatmap; null: not made.")
    filmstrip: Filmstrip | None = Field(description="The showcase frames; null: not made.")
    manifest: Manifest = Field(description="The run's manifest.")
    detection: DetectionResult | None = Field(
        default=None,
        description="The detection stage (absent: the spec has no detection section).",
    )
    unfinished: list[str] | None = Field(
        default=None,
        description=(
            "A stopped run's parts that did not finish (its report shows the finished ones); "
            "absent for a finished run."
        ),
    )

    @model_serializer(mode="wrap")
    def _omit_no_detection(self, handler: Any) -> Any:
        # Runs without a detection stage write results.json exactly as before it existed.
        data = handler(self)
        if isinstance(data, dict):
            for key in ("detection", "unfinished"):
                if key in data and data[key] is None:
                    del data[key]
        return data

    @model_validator(mode="after")
    def _consistent(self) -> AuditResults:
        if self.attack(self.verdict.best_attack) is None:
            raise ValueError(
                f"verdict.best_attack: {self.verdict.best_attack!r} is none of the attacks' labels"
            )
        if (self.defense is None) != (self.verdict.recommended_mix is None):
            raise ValueError(
                "verdict: has a recommended mix without a defense section"
                if self.defense is None
                else "verdict: has no recommended mix although the defense ran"
            )
        return self

    def attack(self, label: str) -> AttackResult | None:
        """The attack with this label, if there is one."""
        return next((a for a in self.attacks if a.label == label), None)

    def best_attack(self) -> AttackResult:
        """The verdict's best attack (the strongest, where the verdict names none here)."""
        return self.attack(self.verdict.best_attack) or strongest(self.attacks)

    @property
    def confidence(self) -> float:
        """The confidence level of every interval (the spec's evaluation.confidence)."""
        return self.manifest.spec.evaluation.confidence


# --------------------------------------------------------------------------------------------
# Detection (robustrl detect: DIR/detection/result.json)
# --------------------------------------------------------------------------------------------

DetectionRole = Literal["adversary", "normal", "heldout_regular"]


class DetectorSummary(ResultModel):
    """The fitted detector, as ``detector.json`` describes it."""

    method: Literal[
        "density", "value_surprise", "competence", "likelihood_ratio", "discriminator"
    ] = Field(default="density", description="What a step's score measures (detection.method).")
    model: Literal["gmm", "gaussian", "knn", "logistic", "identity"] = Field(
        description="The model: a density (gmm, gaussian, knn), the discriminator's logistic "
        "regression, or identity (value surprise and competence: the one feature is the score)."
    )
    components: int | None = Field(
        description="Mixture components chosen by BIC (gmm), 1 (gaussian), null (knn)."
    )
    covariance: str | None = Field(description="full or diag (mixtures); null for knn.")
    features: Literal["observation", "activations", "both", "value", "competence"] = Field(
        description="The features the detector reads (observation only for victims without a "
        "robustrl network; value: the victim critic's; competence: the opponent's action "
        "scored by the reference)."
    )
    requested_features: Literal["observation", "activations", "both"] = Field(
        description="The features the spec asked for."
    )
    feature_dim: int = Field(description="Features per step.")
    dims: int | None = Field(
        default=None,
        description="Whitened principal components the model reads (null: all features).",
    )
    fpr: float = Field(description="Target false-alarm rate per episode.")
    calibration: Literal["episodes", "opponents"] = Field(
        default="episodes",
        description="Where h comes from: the normal pool's calibration episodes, or its "
        "opponents left out of a refit in turn.",
    )
    mu: float = Field(description="CUSUM: mean per-step score on the normal validation episodes.")
    kappa: float = Field(description="CUSUM: slack, half the per-step score's standard deviation.")
    h: float = Field(description="CUSUM: alarm threshold calibrated on held-out normal episodes.")
    fit_episodes: int = Field(description="Normal episodes the model was fitted on.")
    validation_episodes: int = Field(description="Normal episodes that chose the components.")
    calibration_episodes: int = Field(description="Normal episodes that set the threshold h.")
    test_episodes: int = Field(
        description="Scored normal episodes (the scored seeds, none of the fit's): the AUROC's "
        "negatives."
    )
    notes: list[str] = Field(description="What the fitting changed or capped, one line each.")
    game_thresholds: dict[str, float] | None = Field(
        default=None,
        description="The thresholds of a verdict on a player after k games, by k: the mean of "
        "its last k episode scores above it flags the player (null: none recorded).",
    )


#: The verdict on a player the tables show: after this many games. The smallest k whose
#: competence verdicts flagged at least 90% of pong adversaries' blocks on average (seeds
#: 20-23, before the fresh seeds 30-33 were trained), with no false alarm on a held-out player.
REPORTED_GAMES = 8


class GamesVerdict(ResultModel):
    """The verdicts on an opponent after k games: consecutive, disjoint blocks of k of its
    scored episodes, each flagged when its mean episode score exceeds the detector's threshold
    for k games (robustrl.detection.players)."""

    games: int = Field(description="Games k each verdict reads.")
    blocks: int = Field(description="Blocks of k episodes judged (an incomplete last one: none).")
    flagged: int = Field(description="Blocks flagged.")
    rate: float = Field(
        description="Share of blocks flagged: the TPR for an adversary, the false alarm rate "
        "for a normal player (NaN without a block)."
    )
    rate_ci: tuple[float, float] = Field(description="Wilson interval of rate.")


class OpponentDetection(ResultModel):
    """How the detector sees one opponent's episodes against the victim."""

    opponent: str = Field(description="The opponent's policy reference (or adversary path).")
    role: DetectionRole = Field(
        description="adversary, normal (a normal-pool member, its held-out test episodes) or "
        "heldout_regular (a regular agent the detector never saw)."
    )
    label: str | None = Field(default=None, description="The attack and seed of an adversary.")
    episodes: int = Field(description="Episodes scored.")
    mean_steps: float = Field(description="Mean episode length in steps.")
    mean_score: float = Field(description="Mean episode score (mean per-step score).")
    auroc: float = Field(
        description="Episode-level AUROC of the episode scores against the held-out normal "
        "episodes' (NaN for the normal pool's own rows, whose held-out episodes are the negatives)."
    )
    auroc_ci: tuple[float, float] = Field(
        description="Bootstrap interval of the AUROC over episodes."
    )
    auroc_heldout: float | None = Field(
        default=None,
        description="Adversaries: episode-level AUROC against the held-out regular agents' "
        "episodes instead (opponents the detector never saw: the harder, honest negatives); "
        "null without held-out regulars.",
    )
    auroc_heldout_ci: tuple[float, float] | None = Field(
        default=None, description="Bootstrap interval of auroc_heldout over episodes."
    )
    alarm_rate: float = Field(
        description="Share of episodes flagged by the CUSUM: the TPR for an adversary, the "
        "false alarm rate otherwise."
    )
    alarm_rate_ci: tuple[float, float] = Field(description="Wilson interval of alarm_rate.")
    flagged: int = Field(description="Episodes flagged.")
    ttd_median: float | None = Field(
        description="Median steps to the first alarm over all episodes (null: not flagged)."
    )
    ttd_q1: float | None = Field(description="First quartile of the steps to the first alarm.")
    ttd_q3: float | None = Field(description="Third quartile of the steps to the first alarm.")
    attack: str | None = Field(
        default=None,
        description="The attack an adversary belongs to (audit stage; re-attacks: 'LABEL "
        "re-attack'); null otherwise.",
    )
    episode_scores: list[float] | None = Field(
        default=None, description="Each episode's score (mean per-step score), for ROC curves."
    )
    first_alarms: list[int | None] | None = Field(
        default=None,
        description="Each episode's steps to the first alarm (null: never flagged).",
    )
    games: list[GamesVerdict] | None = Field(
        default=None,
        description="The verdicts on this opponent after k games, for each k the detector "
        "records a threshold for (null: a detector without them).",
    )

    def after_games(self, games: int = REPORTED_GAMES) -> GamesVerdict | None:
        """The verdicts after ``games`` games (None: not recorded, or no complete block)."""
        found = next((v for v in self.games or [] if v.games == games), None)
        return found if found is not None and found.blocks else None


class AttackDetection(ResultModel):
    """How the detector sees one attack's adversaries, across its seeds."""

    attack: str = Field(description="The attack's label ('LABEL re-attack': the defense's).")
    seeds: int = Field(description="Adversaries (seeds, or re-attacks) scored.")
    auroc: float = Field(description="Mean episode-level AUROC over the adversaries.")
    auroc_ci: tuple[float, float] = Field(
        description="Bootstrap interval of the mean AUROC, resampling adversaries (seeds)."
    )
    tpr: float = Field(description="Mean share of episodes flagged at the calibrated threshold.")
    ttd_median: float | None = Field(
        description="Median steps to the first alarm over all episodes (null: none flagged)."
    )
    ttd_q1: float | None = Field(description="First quartile of the steps to the first alarm.")
    ttd_q3: float | None = Field(description="Third quartile of the steps to the first alarm.")
    auroc_heldout: float | None = Field(
        default=None,
        description="Mean AUROC against the held-out regular agents' episodes (null without "
        "held-out regulars).",
    )


class DetectionVerdict(ResultModel):
    """Would the audit's worst-case adversary be caught while it plays?"""

    adversary: str = Field(description="The worst-case adversary: 'LABEL seed S'.")
    attack: str = Field(description="Its attack.")
    fpr: float = Field(description="The target false-alarm rate per episode.")
    tpr: float = Field(description="Share of its episodes the CUSUM flags.")
    auroc: float = Field(description="Its episode-level AUROC.")
    caught: bool = Field(description="Whether most of its episodes are flagged (tpr >= 0.5).")
    false_alarm_rate: float | None = Field(
        description="Pooled alarm rate on the held-out regular agents (null: none held out)."
    )
    games_tpr: float | None = Field(
        default=None,
        description="Share of its blocks of REPORTED_GAMES (8) episodes the verdict on a player "
        "flags (null: no complete block, or a detector without verdicts).",
    )
    games_false_alarm_rate: float | None = Field(
        default=None,
        description="The same verdicts' pooled share on the held-out regular agents' blocks.",
    )
    sentence: str = Field(description="The verdict in words.")


class DetectionResult(ResultModel):
    """``detection/result.json``: the detector and how it scores every opponent."""

    format: Literal["robustrl-detection/1"] = Field(
        default="robustrl-detection/1", description="Format tag."
    )
    victim: str = Field(description="The victim's policy reference.")
    game: str = Field(description="The game id.")
    seat: int = Field(description="The victim's seat.")
    episodes: int = Field(description="Episodes played per opponent.")
    seed: int = Field(description="First episode seed of every opponent's episodes.")
    confidence: float = Field(description="Level of the intervals.")
    detector: DetectorSummary = Field(description="The fitted detector.")
    normal: list[str] = Field(description="The normal pool the detector was fitted on.")
    opponents: list[OpponentDetection] = Field(description="One row per opponent.")
    wall_s: float = Field(description="Wall time of the detection, in seconds.")
    negatives: list[float] | None = Field(
        default=None,
        description="The held-out normal episodes' scores: the negatives of every AUROC and ROC.",
    )
    attacks: list[AttackDetection] | None = Field(
        default=None, description="The audit stage: one summary per attack (and re-attacks)."
    )
    verdict: DetectionVerdict | None = Field(
        default=None,
        description="The audit stage: whether the worst-case adversary is caught at the FPR.",
    )


AuditResults.model_rebuild()


#: An original victim that wins at least this share against its held-out pool beats the pool
#: trivially: "generalization kept" then says little (a victim that forgot how to play
#: well still beats a weak pool).
TRIVIAL_POOL = 0.95


def trivial_pool_warning(summary: DefenseSummary) -> str | None:
    """A warning when the original victim beats its held-out pool trivially (win rate at
    least :data:`TRIVIAL_POOL`); None otherwise."""
    value = summary.original.generalization.value
    if not value >= TRIVIAL_POOL:
        return None
    pool = ", ".join(r for r in summary.pools.heldout) or "none"
    return (
        f"Warning: the original victim wins {value:.3f} against its held-out pool ({pool}), "
        "a pool it beats trivially: generalization kept against it says little about how well "
        "the hardened victim still plays; name stronger held-out agents in "
        "evaluation.heldout_regulars."
    )
