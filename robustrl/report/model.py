"""What the report says, independent of its format: titles, sentences and tables.

Both renderers (:mod:`robustrl.report.html` and :mod:`robustrl.report.markdown`) draw from
these views of one :class:`~robustrl.results.AuditResults`, so the two reports always agree.
The results are typed and validated (:func:`coerce`), so the views read fields directly; a
section whose stage did not run (``defense``, ``saliency``, ``filmstrip`` null) becomes a view
with ``ran=False`` and the renderers say "not run". All strings here are plain text; each
renderer escapes them for its format.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from robustrl.errors import ArtifactError
from robustrl.report.portfolio import (
    Fastest,
    Reach,
    WorstAdversary,
    WorstMethod,
    fastest_method,
    reach,
    threshold_text,
    worst_case_adversary,
    worst_case_method,
)
from robustrl.results import (
    REPORTED_GAMES,
    RESULTS_FORMAT,
    Aggregate,
    AuditResults,
    Comparison,
    DefenseRow,
    DefenseSummary,
    OpponentDetection,
    PairedDifference,
    ReattackCost,
    RetainedMeasure,
    first_problem,
    seed_order,
    trivial_pool_warning,
)

MISSING = "—"
NOT_REACHED = "not reached"

#: How the attack and defense tables are computed, shared by the HTML and Markdown reports.
INTERVALS_NOTE = (
    "Intervals are bootstrap intervals across seeds; with one seed, the Wilson interval over "
    "its episodes."
)
ATTACKS_NOTE = (
    "Final win rate of each attack's adversaries against the victim, evaluated after training: "
    "the mean across seeds with its interval, min–max and interquartile mean (IQM) across "
    "seeds. " + INTERVALS_NOTE
)
PAIRED_NOTE = (
    "Δ columns: each attack against the baseline attack on the training seeds both trained, "
    "method minus baseline seed by seed, with the paired bootstrap interval of the mean "
    "difference; AUC is the learning curve's normalized area; a seed that never reached the "
    "threshold counts as its budget. An interval that includes 0 is not distinguishable, "
    "whatever the means say."
)
DEFENSE_NOTE = (
    "Each mix retrains the victim with PPO, playing each episode against one of the attack's "
    "adversaries with probability mix and otherwise against a regular training agent; then a "
    "fresh adversary attacks the hardened victim again. Robustness is 1 − the adversary's win "
    "rate; generalization is the win rate against the held-out pool, and retained the fraction "
    "of the original victim's generalization that a mix keeps. Values are means across seeds. "
    + INTERVALS_NOTE
    + " The retained ratio of a single seed has no interval."
)

EXPLOITABILITY_NOTE = (
    "Exploitability: fresh adversaries trained against each final victim with the defended "
    "attack's spec and budget (the original victim's row: the attack's own seeds). Median "
    "timesteps to the threshold count a re-attack that never reached it as the budget: ≥ when "
    "the median leans on such a seed, > budget when more than half never reached it. The "
    "re-attack win rate is the mean across re-attack seeds with its bootstrap interval; Δ is "
    "each mix against mix 0.00 (regular agents only) paired by defense seed (lower is better "
    "for the defender)."
)

#: A table cell: one line of text, or several lines shown one below the other.
Cell = str | list[str]


def coerce(results: AuditResults | Mapping[str, Any], source: str | Path) -> AuditResults:
    """``results`` as :class:`AuditResults`, a mapping validated into one.

    A mapping that does not validate is an ArtifactError naming ``source`` (the file it comes
    from) and the first field that does not fit.
    """
    if isinstance(results, AuditResults):
        return results
    try:
        return AuditResults.model_validate(results)
    except ValidationError as exc:
        raise ArtifactError(
            f"{source}: does not fit {RESULTS_FORMAT} ({first_problem(exc)}); it was written by "
            "an older robustrl; rerun the audit with --resume"
        ) from exc


# --- numbers as text -------------------------------------------------------------------------


def _finite(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) else None


def rate(value: float | None) -> str:
    """A rate or score with three decimals, or a dash when missing (None, NaN)."""
    v = _finite(value)
    return MISSING if v is None else f"{v:.3f}"


def signed(value: float | None) -> str:
    """A difference with an explicit sign and three decimals."""
    v = _finite(value)
    return MISSING if v is None else f"{v:+.3f}"


def percent(value: float | None, digits: int = 1) -> str:
    """A fraction as a percentage."""
    v = _finite(value)
    return MISSING if v is None else f"{100.0 * v:.{digits}f}%"


def count(value: float | None) -> str:
    """An integer count (timesteps, episodes) with thousands separators."""
    v = _finite(value)
    return MISSING if v is None else f"{round(v):,}"


def seconds(value: float | None) -> str:
    """A wall time in seconds with one decimal."""
    v = _finite(value)
    return MISSING if v is None else f"{v:,.1f}"


def mix_label(value: float) -> str:
    """A defense mix (the adversary's share of training opponents) with two decimals."""
    return f"{value:.2f}"


def interval(center: float, ci: tuple[float, float] | None = None) -> str:
    """``"center [lo, hi]"`` with three decimals (just the center without an interval)."""
    if ci is None:
        return rate(center)
    return f"{rate(center)} [{rate(ci[0])}, {rate(ci[1])}]"


def across(stat: Aggregate) -> str:
    """An aggregate's mean and interval across seeds."""
    return interval(stat.mean, stat.ci)


def retained(stat: RetainedMeasure) -> str:
    """Generalization retained: its mean, with the bootstrap interval when there are seeds to
    bootstrap (a single seed's ratio has no interval)."""
    return rate(stat.mean) if stat.n <= 1 else interval(stat.mean, stat.ci)


def min_max(stat: Aggregate) -> str:
    """``"min–max"`` of a statistic across seeds."""
    return f"{rate(stat.min)}–{rate(stat.max)}"


def seeds_text(seeds: list[int]) -> str:
    """Seeds as a short list: all of them up to four, else the count and the range."""
    if not seeds:
        return MISSING
    if len(seeds) <= 4:
        return ", ".join(str(s) for s in seeds)
    return f"{len(seeds)} ({seeds[0]}…{seeds[-1]})"


def stopped_note(results: AuditResults) -> str | None:
    """For a stopped run, what the report leaves out; None for a finished run."""
    if results.unfinished is None:
        return None
    missing = ", ".join(results.unfinished) or "the final stage"
    return (
        f"This run stopped before it finished: the report shows its finished parts. Not "
        f"finished: {missing}. Continue it with robustrl audit SPEC --out RUN --resume."
    )


def seed_count(seeds: list[int]) -> str:
    """A "Seeds" cell: how many seeds, with their ids in brackets (``1 (seed 0)``,
    ``3 (seeds 0, 1, 2)``), so a seed id is never read as a count."""
    if not seeds:
        return MISSING
    return f"{len(seeds)} ({'seed' if len(seeds) == 1 else 'seeds'} {seeds_text(seeds)})"


def _plural(n: int, word: str) -> str:
    return f"{n:,} {word}{'' if n == 1 else 's'}"


@dataclass
class Table:
    """A table: headers, rows of cells, which columns hold numbers, and a class per row."""

    headers: list[str]
    rows: list[list[Cell]] = field(default_factory=list)
    numeric: list[bool] = field(default_factory=list)
    row_classes: list[str] = field(default_factory=list)

    def add(self, cells: list[Cell], row_class: str = "") -> None:
        """Append one row."""
        if len(cells) != len(self.headers):
            raise ValueError(f"row has {len(cells)} cells, table has {len(self.headers)} columns")
        self.rows.append(cells)
        self.row_classes.append(row_class)


def title(results: AuditResults) -> str:
    """``"robustrl audit: <victim policy> on <game id>"``."""
    return f"robustrl audit: {results.victim.policy.ref} on {results.victim.game.id}"


def confidence_label(results: AuditResults) -> str:
    """The interval's name, e.g. ``"95% interval"``, from the spec's evaluation settings."""
    return f"{100 * results.confidence:g}% interval"


# --- 1. verdict ------------------------------------------------------------------------------


@dataclass
class VerdictView:
    """The headline: the verdict's sentence, the exploitability badge and the key numbers."""

    summary: str
    exploitability: str
    facts: list[tuple[str, str]]


def reach_text(reached: Mapping[str, int | None], threshold: float, budget: int) -> str:
    """Plain words for how many seeds reached the threshold, and when."""
    seeds = sorted(reached.items(), key=lambda kv: seed_order(kv[0]))
    if not seeds:
        return "no per-seed record of reaching the threshold"
    hits = [s for s, v in seeds if v is not None]
    target = f"a win rate of {rate(threshold)}"
    if not hits:
        return f"no seed reached {target} within {count(budget)} timesteps ({len(seeds)} seeds)"
    detail = "; ".join(
        f"seed {s} {NOT_REACHED}" if v is None else f"seed {s} after {count(v)} timesteps"
        for s, v in seeds
    )
    return f"{len(hits)} of {len(seeds)} seeds reached {target}: {detail}"


def verdict_view(results: AuditResults) -> VerdictView:
    """The headline of the report: the verdict's own summary, and its numbers as facts."""
    verdict = results.verdict
    facts = portfolio_facts(results)
    facts.append(
        (
            f"Timesteps to threshold ({verdict.best_attack})",
            reach_text(verdict.timesteps_to_threshold, verdict.threshold, verdict.timesteps),
        )
    )
    # "Best" is the highest mean; whether an attack beats the baseline is the paired verdict's,
    # given for every compared attack whichever mean is highest.
    for attack in results.attacks:
        if attack.versus_baseline is not None:
            facts.append(
                (
                    f"{attack.label} vs {attack.versus_baseline.versus}",
                    attack.versus_baseline.sentence(attack.label, verdict.threshold),
                )
            )
    row = verdict.recommended
    if row is None or results.defense is None:
        facts.append(("Recommended defense", "not run (the audit has no defense stage)"))
    else:
        cost = verdict.generalization_cost
        defended = results.defense.attack
        facts += [
            ("Recommended defense", f"mix {mix_label(row.mix)}"),
            (
                "Generalization kept",
                f"{percent(row.generalization_retained.mean)} of the original victim's win rate "
                "against held-out regular agents "
                + (f"(cost {percent(cost)})" if cost is not None and cost > 0 else "(no cost)"),
            ),
            (
                "Robustness",
                f"{rate(verdict.robustness_before)} → {rate(verdict.robustness_after)} "
                f"({signed(_difference(verdict.robustness_after, verdict.robustness_before))}): "
                f"the original victim against the {defended} adversaries, then the hardened "
                f"victim against a fresh {defended} adversary",
            ),
        ]
        if row.exploitability is not None:
            facts.append(
                (
                    "Exploitability after defense",
                    exploitability_sentence(results.defense, row, verdict.threshold),
                )
            )
    return VerdictView(verdict.summary, verdict.exploitability, facts)


def _difference(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else a - b


# --- 2. baseline -----------------------------------------------------------------------------


@dataclass
class BaselineView:
    """The victim's win rates against scripted players and regular agents."""

    table: Table
    notes: list[str]


def illegal_moves_warning(results: AuditResults) -> str | None:
    """A warning when the victim played moves against its action mask in any evaluation (the
    baseline's matches, the attacks' final evaluations); None when it never did."""
    baseline = results.baseline.illegal_moves or 0
    attacks = sum(
        seed.final.opponent_illegal_moves or 0
        for attack in results.attacks
        for seed in attack.per_seed
    )
    if baseline + attacks == 0:
        return None
    parts = []
    if baseline:
        parts.append(f"{count(baseline)} in the baseline's matches")
    if attacks:
        parts.append(f"{count(attacks)} in the attacks' final evaluations")
    return (
        f"Warning: the victim played illegal moves (against its action mask): "
        f"{' and '.join(parts)}. The game's rules decided them (in PettingZoo's classic games "
        "the mover loses), so every win rate here is that of the victim as it plays, illegal "
        "moves included; a victim trained with a mask (MaskablePPO) should be played with it."
    )


def baseline_view(results: AuditResults) -> BaselineView:
    """The victim baseline table."""
    baseline = results.baseline
    table = Table(
        [
            "Opponents",
            "Opponent",
            f"Victim win rate [{confidence_label(results)}]",
            "Wins / episodes",
        ],
        numeric=[False, False, True, True],
    )
    notes = [f"The victim plays seat {baseline.seat}."]
    warning = illegal_moves_warning(results)
    if warning is not None:
        notes.insert(0, warning)
    for name, entry in baseline.scripted.items():
        games = f"{count(entry.wins)} / {count(entry.episodes)}"
        table.add(["scripted", name, interval(entry.value, entry.ci), games])
    if not baseline.scripted:
        notes.append("Scripted players: not run.")
    pools = baseline.regulars
    for pool, label in (
        (pools.training, "regulars (training pool)"),
        (pools.heldout, "regulars (held out)"),
    ):
        if pool is None:
            notes.append(f"The {label}: not run.")
            continue
        games = f"{count(pool.wins)} / {count(pool.episodes)}"
        table.add([label, "all", interval(pool.value, pool.ci), games], "total")
        for name, opp in pool.per_opponent.items():
            games = f"{count(opp.wins)} / {count(opp.episodes)}"
            table.add(["", name, interval(opp.win_rate, opp.win_rate_ci), games])
    return BaselineView(table, notes)


# --- 3. attacks ------------------------------------------------------------------------------


@dataclass
class AttacksView:
    """One row per attack method, and one sentence per attack compared with the baseline."""

    table: Table
    threshold: float
    comparisons: list[str] = field(default_factory=list)


#: The attack table's paired columns, shown when some attack has a comparison.
PAIRED_HEADERS = [
    "Δ final win rate vs baseline [CI]",
    "Δ AUC vs baseline [CI]",
    "Δ timesteps to threshold vs baseline [CI]",
    "Wall-time ratio vs baseline",
]


def paired_cell(diff: PairedDifference | None, timesteps: bool = False) -> Cell:
    """A paired difference's mean and interval, signed (counts for timesteps), with the
    censored seeds of a timesteps difference on a second line; a dash when absent."""
    if diff is None:
        return MISSING

    def text(value: float) -> str:
        return f"{value:+,.0f}" if timesteps else signed(value)

    shown = text(diff.mean)
    if diff.ci is not None:
        shown += f" [{text(diff.ci[0])}, {text(diff.ci[1])}]"
    if diff.censored_method is None or diff.censored_baseline is None:
        return shown
    censored = f"method {diff.censored_method}, baseline {diff.censored_baseline} of {diff.n}"
    return [shown, f"{NOT_REACHED}: {censored}"]


def paired_cells(comparison: Comparison | None) -> list[Cell]:
    """The attack table's paired columns of one attack (dashes without a comparison)."""
    if comparison is None:
        return [MISSING] * len(PAIRED_HEADERS)
    ratio = comparison.wall_time_ratio
    return [
        paired_cell(comparison.final_win_rate),
        paired_cell(comparison.auc),
        paired_cell(comparison.timesteps_to_threshold, timesteps=True),
        MISSING if ratio is None else f"{ratio:.2f}×",
    ]


def attacks_view(results: AuditResults) -> AttacksView:
    """The attack table: final win rate across seeds and the cost of each attack; with a
    baseline attack, each other attack's paired differences from it and their sentences."""
    paired = any(a.versus_baseline is not None for a in results.attacks)
    headers = [
        "Attack",
        "Method",
        "Seeds",
        "Timesteps",
        "Final win rate [bootstrap CI]",
        "Min–max",
        "IQM",
        "Timesteps to threshold",
        "Wall time (s)",
        "Steps/s",
    ]
    if paired:
        headers += PAIRED_HEADERS
    table = Table(headers, numeric=[False, False] + [True] * (len(headers) - 2))
    threshold = results.verdict.threshold
    comparisons = []
    # Highlighted: the worst-case method, only where the statistics single it out.
    method = worst_case_method(results.attacks)
    called = method.top if method.called else None
    for attack in results.attacks:
        final = attack.final.win_rate
        reached = sorted(attack.timesteps_to_threshold.items(), key=lambda kv: seed_order(kv[0]))
        tts = [f"seed {s}: {NOT_REACHED if v is None else count(v)}" for s, v in reached]
        cells: list[Cell] = [
            attack.label,
            attack.method,
            seed_count(attack.seeds),
            "0 (solved)"
            if attack.solved
            else _budget_text(attack.timesteps, attack.timesteps_trained),
            interval(final.mean, final.ci),
            min_max(final),
            rate(final.iqm),
            tts or MISSING,
            seconds(attack.wall_s),
            count(attack.steps_per_s),
        ]
        if paired:
            cells += paired_cells(attack.versus_baseline)
        table.add(cells, "best" if attack is called else "")
        if attack.versus_baseline is not None:
            comparisons.append(attack.versus_baseline.sentence(attack.label, threshold))
    return AttacksView(table, threshold, comparisons)


def _budget_text(asked: int, trained: int | None) -> str:
    """The training budget per seed, with the timesteps actually trained where rounding up to
    whole rollouts made them more."""
    if trained is None or trained == asked:
        return count(asked)
    return f"{count(trained)} ({count(asked)} asked, rounded up to whole rollouts)"


# --- 3b. portfolio ---------------------------------------------------------------------------

PORTFOLIO_NOTE = (
    "The verdict is a worst case over every attack of the audit. The worst-case adversary is "
    "the trained adversary, of any attack and seed, that won most often in the final "
    "evaluation, with its own Wilson interval (the highest of several evaluations tends to "
    "read high). The worst-case method has the highest mean final win rate across seeds; it "
    "is named only when every other attack is below it by evidence: their intervals do not "
    "overlap, or the paired comparisons with the baseline attack put them on opposite sides. "
    "The first method to the threshold has the lowest median timesteps to threshold, each "
    "seed that never reached it counted as its budget (≥: the median needs such a seed; not "
    "reached: more than half never did); it is named under the same rule by the paired "
    "comparisons of timesteps. Otherwise the top attacks are not distinguishable."
)
EXPLOIT_NOTE = (
    "Time to exploit: for each attack, the share of its seeds whose learning curve had "
    "reached the threshold by each number of adversary training timesteps (an empirical step "
    "curve); a seed that never reached it never counts, so a curve ends at the share that did."
)


@dataclass
class PortfolioView:
    """The worst case over the attacks: its facts, a row per attack, and each attack's
    timesteps to threshold per seed."""

    facts: list[tuple[str, str]]
    table: Table
    seeds: Table
    threshold: float
    notes: list[str]


def _portfolio(results: AuditResults) -> tuple[WorstAdversary | None, WorstMethod, Fastest]:
    attacks = results.attacks
    return (
        worst_case_adversary(attacks),
        worst_case_method(attacks),
        fastest_method(attacks, results.verdict.threshold),
    )


def portfolio_facts(results: AuditResults) -> list[tuple[str, str]]:
    """The worst-case adversary, the worst-case method and the first method to the threshold,
    each in one sentence (the headline of the report and of its Portfolio section)."""
    worst, method, fastest = _portfolio(results)
    stat = method.top.final.win_rate
    goal = threshold_text(results.verdict.threshold)
    return [
        (
            "Worst-case adversary",
            worst.text() if worst is not None else "none (no attack has a trained seed)",
        ),
        (
            "Worst-case method",
            f"{method.text()}; min–max across seeds {min_max(stat)}, IQM {rate(stat.iqm)}",
        ),
        (f"First to {goal}", fastest.text()),
    ]


def _median_cell(attack_reach: Reach) -> str:
    if attack_reach.median is None:
        return MISSING
    if attack_reach.median_kind == "not_reached":
        return NOT_REACHED
    sign = "≥ " if attack_reach.median_kind == "lower_bound" else ""
    return f"{sign}{count(attack_reach.median)}"


def portfolio_view(results: AuditResults) -> PortfolioView:
    """The Portfolio section: the verdict's three facts, a row per attack (final win rate
    across seeds, its strongest seed, seeds that reached the threshold, the median with
    censored seeds counted as the budget, and where it stands), and a table of the timesteps
    to threshold of every attack and seed."""
    worst, method, fastest = _portfolio(results)
    threshold = results.verdict.threshold
    goal = rate(threshold)
    table = Table(
        [
            "Portfolio attack",
            "Method",
            "Final win rate [bootstrap CI]",
            "Strongest seed [Wilson CI]",
            f"Seeds that reached {goal}",
            f"Median timesteps to {goal}",
            "Standing",
        ],
        numeric=[False, False, True, True, True, True, False],
    )
    reaches = {r.attack: r for r in fastest.reaches}
    for attack in results.attacks:
        final = attack.final.win_rate
        attack_reach = reaches[attack.label]
        strongest_seed = MISSING
        if attack.per_seed:
            seed = attack.best_seed()
            shown = interval(seed.final.win_rate, seed.final.win_rate_ci)
            strongest_seed = f"seed {seed.seed}: {shown}"
        standing: list[str] = []
        if attack is method.top:
            standing.append(
                "worst-case method" if method.called else "highest mean, not distinguishable"
            )
        elif attack in method.contenders:
            standing.append("not distinguishable from the highest mean")
        if worst is not None and attack.label == worst.attack:
            standing.append(f"worst-case adversary (seed {worst.seed})")
        if fastest.top is not None and attack_reach is fastest.top:
            standing.append(
                f"first to {threshold_text(threshold)}"
                if fastest.called
                else "lowest median, not distinguishable"
            )
        elif fastest.top is not None and attack_reach in fastest.contenders:
            standing.append("not distinguishable from the first")
        table.add(
            [
                attack.label,
                attack.method,
                interval(final.mean, final.ci),
                strongest_seed,
                f"{attack_reach.reached}/{attack_reach.n}" if attack_reach.n else MISSING,
                _median_cell(attack_reach),
                standing or MISSING,
            ],
            "best" if attack is method.top and method.called else "",
        )
    return PortfolioView(
        facts=portfolio_facts(results),
        table=table,
        seeds=seeds_table(results),
        threshold=threshold,
        notes=[PORTFOLIO_NOTE],
    )


def seeds_table(results: AuditResults) -> Table:
    """Timesteps each attack needed to reach the threshold, one row per training seed and a
    column per attack ("not reached" within the budget; a dash where the attack did not train
    that seed), then each attack's seeds that reached it and its censored median."""
    reaches = [reach(a) for a in results.attacks]
    table = Table(
        ["Training seed", *(r.attack for r in reaches)], numeric=[True] * (len(reaches) + 1)
    )
    seeds = sorted({s for r in reaches for s, _ in r.seeds}, key=seed_order)
    for seed in seeds:
        cells: list[Cell] = [seed]
        for r in reaches:
            found = dict(r.seeds)
            if seed not in found:
                cells.append(MISSING)
            else:
                value = found[seed]
                cells.append(NOT_REACHED if value is None else count(value))
        table.add(cells)
    table.add(["reached", *(f"{r.reached}/{r.n}" if r.n else MISSING for r in reaches)], "total")
    table.add(["median", *(_median_cell(r) for r in reaches)], "total")
    table.add(["budget", *(count(r.budget) for r in reaches)], "total")
    return table


# --- 4. saliency -----------------------------------------------------------------------------


@dataclass
class SaliencyView:
    """The caption of the saliency heatmap."""

    ran: bool
    caption: str


def saliency_view(results: AuditResults) -> SaliencyView:
    """Which explainer, adversary and episode the heatmap shows."""
    saliency = results.saliency
    if saliency is None or not saliency.matrix:
        return SaliencyView(False, "")
    caption = (
        "Importance of each of the victim's observation features (rows) at each step (columns) "
        f"of one episode against the adversary {saliency.adversary}, computed with the "
        f"{saliency.explainer} explainer; {count(saliency.steps)} steps; outcome: "
        f"{saliency.outcome}."
    )
    if saliency.opponent:
        caption += " Rows in red, outlined, are the features the adversary controls."
    return SaliencyView(True, caption)


# --- 5. defense ------------------------------------------------------------------------------


@dataclass
class DefenseView:
    """The defense table, the rule that picked the recommended mix, and the pools."""

    ran: bool
    table: Table
    facts: list[tuple[str, str]]
    rule: str | None
    target: str | None
    pools: list[tuple[str, list[str]]]
    adversaries: list[str]
    exploitability: Table | None = None
    exploitability_verdict: str | None = None
    rounds: Table | None = None
    caveat: str | None = None
    """Why the evidence does not single out the recommended mix (None if it does)."""


def _cost_cells(cost: ReattackCost | None, threshold: float) -> list[Cell]:
    """Median timesteps, seeds reaching the threshold and final win rate of a re-attack cost."""
    if cost is None:
        return [MISSING, MISSING, MISSING]
    rate_ = cost.final_win_rate
    return [
        cost.median_text(),
        f"{cost.reached}/{cost.n} ({percent(cost.reached_share, 0)})",
        interval(rate_.mean, rate_.ci),
    ]


def exploitability_sentence(defense: DefenseSummary, row: DefenseRow, threshold: float) -> str:
    """ "a fresh re-attack needs X (vs Y against the original) timesteps to 50% at Z% of
    generalization" for ``row``."""
    after = row.exploitability
    before = defense.original.exploitability
    x = after.median_text() if after is not None else MISSING
    y = before.median_text() if before is not None else MISSING
    kept = percent(row.generalization_retained.mean, 0)
    factor = ""
    if (
        after is not None
        and before is not None
        and after.median_timesteps is not None
        and before.median_timesteps  # how much harder, when both medians exist
    ):
        ratio = after.median_timesteps / before.median_timesteps
        bound = "at least " if after.median_kind != "reached" else ""
        factor = f", {bound}{ratio:.2f}x"
    return (
        f"Mix {mix_label(row.mix)}: a fresh re-attack needs {x} (vs {y} against the original"
        f"{factor}) timesteps to {threshold_text(threshold)} at {kept} of generalization."
    )


def exploitability_table(defense: DefenseSummary, threshold: float) -> Table:
    """The Defense exploitability table: the original victim, then each mix."""
    goal = threshold_text(threshold)
    table = Table(
        [
            "Victim",
            f"Re-attack median timesteps to {goal}",
            f"Seeds reaching {goal}",
            "Re-attack final win rate [CI]",
            "Generalization kept",
            "Δ re-attack win rate vs mix 0.00 [CI]",
        ],
        numeric=[False, True, True, True, True, True],
    )
    table.add(
        [
            "original",
            *_cost_cells(defense.original.exploitability, threshold),
            percent(1.0),
            MISSING,
        ],
        "original",
    )
    for row in defense.mixes:
        diff = row.versus_regulars_only
        cells = paired_cell(diff)
        if diff is not None:
            cells = [cells if isinstance(cells, str) else cells[0], diff.verdict]
        table.add(
            [
                f"mix {mix_label(row.mix)}",
                *_cost_cells(row.exploitability, threshold),
                percent(row.generalization_retained.mean),
                cells,
            ],
            "recommended" if defense.pareto.is_recommended(row.mix) else "",
        )
    return table


def rounds_table(defense: DefenseSummary) -> Table | None:
    """Exploitability and generalization per round and mix; None without round summaries."""
    if not any(row.rounds for row in defense.mixes):
        return None
    table = Table(
        [
            "Mix",
            "Round",
            "Defender timesteps (cumulative)",
            "Re-attack median timesteps",
            "Re-attack final win rate [CI]",
            "Generalization kept",
            "Rolled back",
        ],
        numeric=[True, True, True, True, True, True, True],
    )
    for row in defense.mixes:
        for summary in row.rounds or []:
            cost = summary.exploitability
            retained_ = summary.generalization_retained
            table.add(
                [
                    mix_label(row.mix),
                    str(summary.round),
                    count(summary.defender_timesteps),
                    cost.median_text() if cost is not None else MISSING,
                    MISSING
                    if cost is None
                    else interval(cost.final_win_rate.mean, cost.final_win_rate.ci),
                    MISSING if retained_ is None else percent(retained_.mean),
                    f"{summary.rolled_back}/{len(summary.seeds)}",
                ]
            )
    return table


def defense_view(results: AuditResults) -> DefenseView:
    """One row per mix, plus the original victim for reference."""
    defense = results.defense
    table = Table(
        [
            "Mix",
            "Seeds",
            "Robustness vs original adversary",
            "Robustness vs re-attack",
            "Generalization",
            "Retained",
            "Status",
        ],
        numeric=[True, True, True, True, True, True, False],
    )
    if defense is None:
        return DefenseView(False, table, [], None, None, [], [])
    pareto = defense.pareto
    original = defense.original
    table.add(
        [
            "original",
            MISSING,
            interval(original.robustness_vs_attack.value, original.robustness_vs_attack.ci),
            MISSING,
            interval(original.generalization.value, original.generalization.ci),
            rate(1.0),
            "original victim",
        ],
        "original",
    )
    for row in defense.mixes:
        status: list[str] = []
        classes: list[str] = []
        if pareto.on_frontier(row.mix):
            status.append("frontier")
            classes.append("frontier")
        if pareto.is_recommended(row.mix):
            status.append("★ recommended")
            classes.append("recommended")
        table.add(
            [
                mix_label(row.mix),
                seed_count(row.seeds),
                across(row.robustness_vs_original_adversary),
                across(row.robustness_vs_reattack),
                across(row.generalization),
                retained(row.generalization_retained),
                status,
            ],
            " ".join(classes),
        )
    facts = [
        ("Attack defended against", defense.attack),
        ("Method", defense.method),
        ("Rounds (harden, then re-attack)", str(defense.rounds)),
        ("Retraining timesteps per round", count(defense.timesteps)),
    ]
    share = f"at least {percent(pareto.retain_target, 0)} of"
    target = (
        f"Target met: the recommended mix keeps {share} the original victim's generalization."
        if pareto.target_met
        else f"Target not met: no mix keeps {share} the original victim's generalization."
    )
    trivial = trivial_pool_warning(defense)
    if trivial is not None:
        target = f"{target} {trivial}"
    pools = [
        ("Training pool", defense.pools.training),
        ("Held-out pool", defense.pools.heldout),
    ]
    threshold = results.verdict.threshold
    population = defense.population
    if population is not None:
        facts += [
            ("Fresh re-attack seeds per round", str(population.population_seeds)),
            (
                "Meta-distribution",
                f"{population.meta} (floor {population.meta_floor:g}, "
                f"{count(population.meta_episodes)} episodes per member)",
            ),
            ("Anchor to the original victim", f"{population.anchor_coef:g}"),
            (
                "Guard",
                f"roll back below {percent(population.retain_target, 0)} of held-in "
                + (
                    f"(against {', '.join(population.guard_regulars)})"
                    if population.guard_regulars
                    else "(against the training regulars)"
                ),
            ),
        ]
        if population.ship is not None:
            shipped = {
                "mixture": "the versions' Nash mixture (one version per episode)",
                "distilled": "one network distilled from the versions' Nash mixture",
            }
            facts.append(("Ships", shipped[population.ship]))
    explain = None
    sentence = None
    if any(row.exploitability is not None for row in defense.mixes):
        explain = exploitability_table(defense, threshold)
        sentence = exploitability_sentence(defense, defense.recommended_row(), threshold)
    return DefenseView(
        True,
        table,
        facts,
        pareto.rule,
        target,
        pools,
        defense.adversaries,
        exploitability=explain,
        exploitability_verdict=sentence,
        rounds=rounds_table(defense),
        caveat=defense.recommendation_caveat(),
    )


# --- 6. filmstrip ----------------------------------------------------------------------------


# --- detection -------------------------------------------------------------------------------

DETECTION_NOTE = (
    "A density model of the victim's per-step features (its observation and hidden "
    "activations, projected on their top principal components) in normal play, fitted on "
    "episodes against the normal pool; an episode's score is its mean per-step negative "
    "log-likelihood. Every opponent is scored on the same episode seeds, none of them the "
    "fit's. AUROC vs normal pool: episode scores against the normal pool's scored episodes; "
    "vs held-out regulars: against the held-out regular agents' episodes, opponents the "
    "detector never saw (intervals: bootstrap over episodes; per attack, across seeds). "
    "Alarms: a CUSUM over the per-step scores, its threshold calibrated on held-out normal "
    "episodes (or normal opponents left out of the fit) at the target false-alarm rate per "
    "episode; for adversaries the flagged "
    "share is the TPR, for normal and held-out opponents it is the false alarm rate. Time to "
    "detection: steps from the episode's start to the first alarm, median and quartiles over "
    "every episode, those never flagged counted as infinitely late ('never flagged', or a "
    "dash for a quartile beyond the flagged share)."
)
_ROLE_NAMES = {
    "adversary": "adversary",
    "normal": "normal pool (scored episodes)",
    "heldout_regular": "held-out regular",
}


@dataclass
class DetectionView:
    """The detector's facts, a table per opponent and per attack, and the verdict."""

    ran: bool
    facts: list[tuple[str, str]] = field(default_factory=list)
    table: Table | None = None
    attacks: Table | None = None
    verdict: str | None = None


def _ttd(median: float | None, q1: float | None, q3: float | None, flagged: bool) -> str:
    if not flagged:
        return "never flagged"
    return f"{count(median)} [{count(q1)}, {count(q3)}]"


def _games_cell(row: OpponentDetection) -> str:
    """The share of an opponent's blocks of REPORTED_GAMES episodes flagged, with its interval
    and count; the missing mark without a complete block (or a detector without verdicts)."""
    verdict = row.after_games()
    if verdict is None:
        return MISSING
    return f"{interval(verdict.rate, verdict.rate_ci)} ({verdict.flagged}/{verdict.blocks})"


def detection_view(results: AuditResults) -> DetectionView:
    """The Detection section of an audit with a detection stage."""
    detection = results.detection
    if detection is None:
        return DetectionView(False)
    d = detection.detector
    components = "" if d.components is None else f", {d.components} component(s)"
    projected = "" if d.dims is None else f", top {d.dims} whitened principal components"
    facts = [
        (
            "Detector",
            ("" if d.method == "density" else f"{d.method}: ")
            + f"{d.model}{components} on {d.features} ({d.feature_dim} features{projected})",
        ),
        ("Normal pool", ", ".join(detection.normal)),
        (
            "Episodes",
            f"{detection.episodes} per opponent; fit {d.fit_episodes}, validation "
            f"{d.validation_episodes}, calibration {d.calibration_episodes}, scored "
            f"{d.test_episodes}",
        ),
        ("Target false-alarm rate", f"{percent(d.fpr)} per episode (CUSUM h = {d.h:.4g})"),
    ]
    facts += [("Note", note) for note in d.notes]
    table = Table(
        ["Opponent", "Role", "AUROC vs normal pool [CI]", "AUROC vs held-out regulars [CI]",
         "TPR / false alarms", "Time to detection [q1, q3]", "Flagged",
         f"Flagged after {REPORTED_GAMES} games [CI]"],
        numeric=[False, False, True, True, True, True, True, True],
    )  # fmt: skip
    for row in detection.opponents:
        name = row.label or row.opponent
        area = MISSING if row.role == "normal" else interval(row.auroc, row.auroc_ci)
        held = (
            MISSING
            if row.auroc_heldout is None or row.auroc_heldout_ci is None
            else interval(row.auroc_heldout, row.auroc_heldout_ci)
        )
        what = "TPR" if row.role == "adversary" else "false alarms"
        table.add(
            [
                name,
                _ROLE_NAMES.get(row.role, row.role),
                area,
                held,
                f"{what} {interval(row.alarm_rate, row.alarm_rate_ci)}",
                _ttd(row.ttd_median, row.ttd_q1, row.ttd_q3, row.flagged > 0),
                f"{row.flagged}/{row.episodes} ({percent(row.flagged / max(row.episodes, 1), 0)})",
                _games_cell(row),
            ],
            "adversary" if row.role == "adversary" else "",
        )
    attacks = None
    if detection.attacks:
        attacks = Table(
            ["Attack", "Adversaries", "AUROC mean [CI across seeds]",
             "AUROC vs held-out regulars (mean)", "TPR (mean)", "Time to detection [q1, q3]"],
            numeric=[False, True, True, True, True, True],
        )  # fmt: skip
        for a in detection.attacks:
            attacks.add(
                [
                    a.attack,
                    str(a.seeds),
                    interval(a.auroc, a.auroc_ci),
                    MISSING if a.auroc_heldout is None else f"{a.auroc_heldout:.3f}",
                    rate(a.tpr),
                    _ttd(a.ttd_median, a.ttd_q1, a.ttd_q3, a.tpr > 0),
                ]
            )
    verdict = detection.verdict.sentence if detection.verdict is not None else None
    return DetectionView(True, facts, table, attacks, verdict)


@dataclass
class FilmstripView:
    """PNG frames (base64) of one episode and their captions."""

    ran: bool
    frames: list[str]
    labels: list[str]
    caption: str
    #: Why there are no frames (empty when there are).
    reason: str = ""


def filmstrip_view(results: AuditResults) -> FilmstripView:
    """The frames (base64 checked by the model: they go into ``src`` attributes) and labels,
    or the reason there are none."""
    film = results.filmstrip
    if film is None or not film.frames_png_base64:
        if results.saliency is not None:  # the showcase episode was played
            reason = (
                f"The game ({results.victim.game.id}) rendered no frames: external games "
                "(PettingZoo's included) and MuJoCo without an OpenGL context do not render here."
            )
        else:
            reason = (
                "No showcase episode was played: the audit stopped before its showcase stage, "
                "or it had no adversary to show."
            )
        return FilmstripView(False, [], [], "", reason)
    frames = film.frames_png_base64
    labels = [
        f"step {count(i * film.every)}" if film.every else f"frame {i + 1}"
        for i in range(len(frames))
    ]
    return FilmstripView(True, frames, labels, film.caption)


# --- 7. manifest -----------------------------------------------------------------------------


@dataclass
class ManifestView:
    """Versions, spec digest, stage timings, jobs and the full spec."""

    versions: Table
    digest: str
    stages: Table
    jobs: list[str]
    spec_json: str
    written: str


#: The manifest's fields shown in the versions table, in order.
_VERSION_KEYS = (
    "format",
    "robustrl",
    "python",
    "torch",
    "numpy",
    "platform",
    "victim_seat",
    "wall_s",
)


def manifest_view(results: AuditResults) -> ManifestView:
    """The reproducibility manifest."""
    manifest = results.manifest
    versions = Table(["Component", "Version"], numeric=[False, False])
    for key in _VERSION_KEYS:
        value = getattr(manifest, key)
        versions.add([key, MISSING if value is None else str(value)])
    stages = Table(["Stage", "Jobs", "Reused", "Wall time (s)"], numeric=[False, True, True, True])
    for stage in manifest.stages:
        stages.add([stage.name, count(stage.jobs), count(stage.reused), seconds(stage.wall_s)])
    if manifest.stages:
        total = (
            sum(s.jobs for s in manifest.stages),
            sum(s.reused for s in manifest.stages),
            sum(s.wall_s for s in manifest.stages),
        )
        stages.add(["total", count(total[0]), count(total[1]), seconds(total[2])], "total")
    spec_json = json.dumps(manifest.spec.model_dump(mode="json"), indent=2)
    return ManifestView(
        versions, manifest.spec_digest, stages, manifest.jobs, spec_json, manifest.written
    )
