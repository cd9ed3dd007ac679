"""What the report says, independent of its format: titles, sentences and tables.

Both renderers (:mod:`robustrl.report.html` and :mod:`robustrl.report.markdown`) draw from
these views, so the two reports always agree. Every field of ``results.json`` is read
defensively: a missing or null section becomes a view with ``ran=False`` and the renderers say
"not run". All strings here are plain text; each renderer escapes them for its format.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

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
DEFENSE_NOTE = (
    "Each mix retrains the victim with PPO, playing each episode against one of the attack's "
    "adversaries with probability mix and otherwise against a regular training agent; then a "
    "fresh adversary attacks the hardened victim again. Robustness is 1 − the adversary's win "
    "rate; generalization is the win rate against the held-out pool, and retained the fraction "
    "of the original victim's generalization that a mix keeps. Values are means across seeds. "
    + INTERVALS_NOTE
    + " The retained ratio of a single seed has no interval."
)

#: A table cell: one line of text, or several lines shown one below the other.
Cell = str | list[str]


def mapping(value: Any) -> Mapping[str, Any]:
    """``value`` if it is a mapping, else an empty one (so ``.get`` chains never fail)."""
    return value if isinstance(value, Mapping) else {}


def sequence(value: Any) -> list[Any]:
    """``value`` as a list if it is a list or tuple, else an empty list."""
    return list(value) if isinstance(value, list | tuple) else []


def number(value: Any) -> float | None:
    """``value`` as a finite float, or None for anything else (None, NaN, strings, bools)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def rate(value: Any) -> str:
    """A rate or score with three decimals, or a dash when missing."""
    v = number(value)
    return MISSING if v is None else f"{v:.3f}"


def signed(value: Any) -> str:
    """A difference with an explicit sign and three decimals."""
    v = number(value)
    return MISSING if v is None else f"{v:+.3f}"


def percent(value: Any, digits: int = 1) -> str:
    """A fraction as a percentage."""
    v = number(value)
    return MISSING if v is None else f"{100.0 * v:.{digits}f}%"


def count(value: Any) -> str:
    """An integer count (timesteps, episodes) with thousands separators."""
    v = number(value)
    return MISSING if v is None else f"{round(v):,}"


def seconds(value: Any) -> str:
    """A wall time in seconds with one decimal."""
    v = number(value)
    return MISSING if v is None else f"{v:,.1f}"


def mix_label(value: Any) -> str:
    """A defense mix (the adversary's share of training opponents) with two decimals."""
    v = number(value)
    return str(value) if v is None else f"{v:.2f}"


def stat_center(stat: Any) -> float | None:
    """The point estimate of a statistic: its ``mean`` (aggregates) or ``value`` (one run)."""
    stat = mapping(stat)
    center = stat.get("mean")
    if number(center) is None:
        center = stat.get("value", stat.get("win_rate"))
    return number(center)


def stat_ci(stat: Any) -> tuple[float, float] | None:
    """The ``(low, high)`` interval of a statistic, if it has a usable one."""
    stat = mapping(stat)
    ci = sequence(stat.get("ci", stat.get("win_rate_ci")))
    if len(ci) != 2:
        return None
    lo, hi = number(ci[0]), number(ci[1])
    return None if lo is None or hi is None else (lo, hi)


def interval(stat: Any) -> str:
    """``"mean [lo, hi]"`` with three decimals (just the mean when there is no interval)."""
    center = stat_center(stat)
    ci = stat_ci(stat)
    if ci is None:
        return rate(center)
    return f"{rate(center)} [{rate(ci[0])}, {rate(ci[1])}]"


def min_max(stat: Any) -> str:
    """``"min–max"`` of a statistic across seeds."""
    stat = mapping(stat)
    if number(stat.get("min")) is None and number(stat.get("max")) is None:
        return MISSING
    return f"{rate(stat.get('min'))}–{rate(stat.get('max'))}"


def seed_sort_key(seed: Any) -> tuple[int, float, str]:
    """Sort seeds numerically when they look like numbers (JSON keys are strings)."""
    try:
        return (0, float(seed), "")
    except (TypeError, ValueError):
        return (1, 0.0, str(seed))


def same_mix(a: Any, b: Any) -> bool:
    """Whether two mix values are the same mix (floats from JSON compare with a tolerance)."""
    x, y = number(a), number(b)
    if x is None or y is None:
        return a == b and a is not None
    return abs(x - y) < 1e-9


def plain(value: Any) -> str:
    """Any JSON value as one line of text (for labels, paths and policy references)."""
    if value is None:
        return MISSING
    if isinstance(value, str):
        return value
    if isinstance(value, Mapping) and "ref" in value:
        return plain(value["ref"])
    return json.dumps(value, sort_keys=True, default=str)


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


def title(results: Mapping[str, Any]) -> str:
    """``"robustrl audit: <victim policy> on <game id>"``."""
    victim = mapping(results.get("victim"))
    game = victim.get("game")
    game_id = mapping(game).get("id") if isinstance(game, Mapping) else game
    return f"robustrl audit: {plain(victim.get('policy'))} on {plain(game_id)}"


def confidence_label(results: Mapping[str, Any]) -> str:
    """The interval's name, e.g. ``"95% interval"``, from the spec's evaluation settings."""
    spec = mapping(mapping(results.get("manifest")).get("spec"))
    level = number(mapping(spec.get("evaluation")).get("confidence"))
    return "interval" if level is None else f"{100 * level:g}% interval"


# --- 1. verdict ------------------------------------------------------------------------------


@dataclass
class VerdictView:
    """The headline: the ready sentence, the exploitability badge and the key numbers."""

    summary: str | None
    exploitability: str
    facts: list[tuple[str, str]]


def _threshold(results: Mapping[str, Any]) -> float:
    value = number(mapping(results.get("verdict")).get("threshold"))
    return 0.5 if value is None else value


def _timesteps_to_threshold(raw: Any) -> list[tuple[str, Any]]:
    return sorted(
        ((str(k), v) for k, v in mapping(raw).items()), key=lambda kv: seed_sort_key(kv[0])
    )


def reach_text(raw: Any, threshold: float, budget: Any = None) -> str:
    """Plain words for how many seeds reached the threshold, and when."""
    seeds = _timesteps_to_threshold(raw)
    if not seeds:
        return "no per-seed record of reaching the threshold"
    reached = [(s, v) for s, v in seeds if number(v) is not None]
    target = f"a win rate of {rate(threshold)}"
    if not reached:
        within = f" within {count(budget)} timesteps" if number(budget) is not None else ""
        return f"no seed reached {target}{within} ({len(seeds)} seeds)"
    detail = "; ".join(
        f"seed {s} after {count(v)} timesteps"
        if number(v) is not None
        else f"seed {s} {NOT_REACHED}"
        for s, v in seeds
    )
    return f"{len(reached)} of {len(seeds)} seeds reached {target}: {detail}"


def find_attack(results: Mapping[str, Any], label: Any) -> Mapping[str, Any]:
    """The attack entry with this label (or method), else an empty mapping."""
    for attack in sequence(results.get("attacks")):
        attack = mapping(attack)
        if label is not None and label in (attack.get("label"), attack.get("method")):
            return attack
    return {}


def recommended_mix(results: Mapping[str, Any]) -> Mapping[str, Any]:
    """The recommended defense mix's entry (from the verdict, else from the defense section)."""
    verdict = mapping(results.get("verdict"))
    entry = mapping(verdict.get("recommended"))
    if entry:
        return entry
    defense = mapping(results.get("defense"))
    mix = verdict.get("recommended_mix", mapping(defense.get("pareto")).get("recommended"))
    for candidate in sequence(defense.get("mixes")):
        if same_mix(mapping(candidate).get("mix"), mix):
            return mapping(candidate)
    return {}


def recommendation_text(results: Mapping[str, Any]) -> str | None:
    """Which mix is recommended, what it costs in generalization and gains in robustness."""
    defense = mapping(results.get("defense"))
    entry = recommended_mix(results)
    if not defense or not entry:
        return None
    retained = stat_center(entry.get("generalization_retained"))
    if retained is None:
        cost = "its generalization cost is unknown"
    elif retained >= 1.0:
        cost = (
            f"costs nothing in generalization (it keeps {percent(retained)} of the original "
            f"victim's win rate against held-out regulars; 1 − retained = {signed(1.0 - retained)})"
        )
    else:
        cost = (
            f"costs {percent(1.0 - retained)} of generalization (it keeps {percent(retained)} of "
            "the original victim's win rate against held-out regulars; 1 − retained = "
            f"{rate(1.0 - retained)})"
        )
    reattack = stat_center(entry.get("robustness_vs_reattack"))
    original = stat_center(mapping(defense.get("original")).get("robustness_vs_attack"))
    if reattack is None:
        gain = "its robustness against a re-attack is unknown"
    elif original is None:
        gain = f"reaches a robustness of {rate(reattack)} against a fresh re-attack"
    else:
        verb = "gains" if reattack >= original else "loses"
        gain = (
            f"{verb} {rate(abs(reattack - original))} in robustness against a fresh re-attack "
            f"({rate(original)} for the original victim against its attack → {rate(reattack)})"
        )
    return f"Mix {mix_label(entry.get('mix'))} is recommended: it {cost}, and {gain}."


def verdict_view(results: Mapping[str, Any]) -> VerdictView:
    """The headline of the report."""
    verdict = mapping(results.get("verdict"))
    threshold = _threshold(results)
    best = verdict.get("best_attack")
    best_stat = mapping(verdict.get("best_win_rate"))
    attack = find_attack(results, best)
    if not best_stat:
        best_stat = mapping(mapping(attack.get("final")).get("win_rate"))
    facts: list[tuple[str, str]] = []
    if best is not None or best_stat:
        n = number(best_stat.get("n"))
        across = f" across {count(n)} seeds" if n is not None else ""
        facts.append(
            (
                "Best adversary",
                f"{plain(best)} wins {interval(best_stat)} of games against the victim "
                f"(mean and interval{across}; min–max {min_max(best_stat)}; "
                f"IQM {rate(best_stat.get('iqm'))})",
            )
        )
    raw_tts = verdict.get("timesteps_to_threshold", attack.get("timesteps_to_threshold"))
    facts.append(
        ("Timesteps to threshold", reach_text(raw_tts, threshold, attack.get("timesteps")))
    )
    if results.get("defense") is None:
        facts.append(("Recommended defense", "not run (the audit has no defense stage)"))
    else:
        facts.append(
            ("Recommended defense", recommendation_text(results) or "no mix was recommended")
        )
    exploitability = verdict.get("exploitability")
    badge = str(exploitability).lower() if isinstance(exploitability, str) else "unknown"
    summary = verdict.get("summary")
    return VerdictView(summary if isinstance(summary, str) else None, badge, facts)


# --- 2. baseline -----------------------------------------------------------------------------


@dataclass
class BaselineView:
    """The victim's win rates against scripted players and regular agents."""

    ran: bool
    table: Table
    notes: list[str]


def baseline_view(results: Mapping[str, Any]) -> BaselineView:
    """The victim baseline table."""
    baseline = mapping(results.get("baseline"))
    table = Table(
        [
            "Opponents",
            "Opponent",
            f"Victim win rate [{confidence_label(results)}]",
            "Wins / episodes",
        ],
        numeric=[False, False, True, True],
    )
    notes: list[str] = []
    if not baseline:
        return BaselineView(False, table, notes)
    seat = baseline.get("seat")
    if seat is not None:
        notes.append(f"The victim plays seat {plain(seat)}.")

    def games(entry: Mapping[str, Any]) -> str:
        if number(entry.get("wins")) is None or number(entry.get("episodes")) is None:
            return MISSING
        return f"{count(entry.get('wins'))} / {count(entry.get('episodes'))}"

    scripted = mapping(baseline.get("scripted"))
    for name, entry in scripted.items():
        table.add(["scripted", str(name), interval(entry), games(mapping(entry))])
    if not scripted:
        notes.append("Scripted players: not run.")
    regulars = mapping(baseline.get("regulars"))
    for pool, label in (
        ("training", "regulars (training pool)"),
        ("heldout", "regulars (held out)"),
    ):
        entry = mapping(regulars.get(pool))
        if not entry:
            notes.append(f"The {label}: not run.")
            continue
        table.add([label, "all", interval(entry), games(entry)], "total")
        for name, opp in mapping(entry.get("per_opponent")).items():
            table.add(["", str(name), interval(opp), games(mapping(opp))])
    return BaselineView(True, table, notes)


# --- 3. attacks ------------------------------------------------------------------------------


@dataclass
class AttacksView:
    """One row per attack method."""

    ran: bool
    table: Table
    threshold: float


def _seeds_text(seeds: Any) -> str:
    items = sequence(seeds)
    if not items:
        return MISSING
    if len(items) <= 4:
        return ", ".join(plain(s) for s in items)
    return f"{len(items)} ({plain(items[0])}…{plain(items[-1])})"


def attacks_view(results: Mapping[str, Any]) -> AttacksView:
    """The attack table: final win rate across seeds and the cost of each attack."""
    best = mapping(results.get("verdict")).get("best_attack")
    table = Table(
        [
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
        ],
        numeric=[False, False, True, True, True, True, True, True, True, True],
    )
    for raw in sequence(results.get("attacks")):
        attack = mapping(raw)
        final = mapping(mapping(attack.get("final")).get("win_rate"))
        tts_raw = attack.get("timesteps_to_threshold")
        if not mapping(tts_raw):
            tts_raw = {
                str(mapping(s).get("seed")): mapping(s).get("timesteps_to_threshold")
                for s in sequence(attack.get("per_seed"))
            }
        tts = [
            f"seed {s}: {count(v) if number(v) is not None else NOT_REACHED}"
            for s, v in _timesteps_to_threshold(tts_raw)
        ]
        label = attack.get("label", attack.get("method"))
        table.add(
            [
                plain(label),
                plain(attack.get("method")),
                _seeds_text(attack.get("seeds")),
                count(attack.get("timesteps")),
                interval(final),
                min_max(final),
                rate(final.get("iqm")),
                tts or MISSING,
                seconds(attack.get("wall_s")),
                count(attack.get("steps_per_s")),
            ],
            "best" if best is not None and label == best else "",
        )
    return AttacksView(bool(table.rows), table, _threshold(results))


# --- 4. saliency -----------------------------------------------------------------------------


@dataclass
class SaliencyView:
    """The caption of the saliency heatmap."""

    ran: bool
    caption: str


def saliency_view(results: Mapping[str, Any]) -> SaliencyView:
    """Which explainer, adversary and episode the heatmap shows."""
    saliency = mapping(results.get("saliency"))
    if not saliency or not sequence(saliency.get("matrix")):
        return SaliencyView(False, "")
    parts = [
        f"Importance of each of the victim's observation features (rows) at each step (columns) "
        f"of one episode against the adversary {plain(saliency.get('adversary'))}, "
        f"computed with the {plain(saliency.get('explainer'))} explainer"
    ]
    steps, outcome = saliency.get("steps"), saliency.get("outcome")
    if number(steps) is not None:
        parts.append(f"{count(steps)} steps")
    if outcome is not None:
        parts.append(f"outcome: {plain(outcome)}")
    caption = "; ".join(parts) + "."
    if sequence(saliency.get("opponent")):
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


def defense_view(results: Mapping[str, Any]) -> DefenseView:
    """One row per mix, plus the original victim for reference."""
    defense = mapping(results.get("defense"))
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
    if not defense:
        return DefenseView(False, table, [], None, None, [], [])
    pareto = mapping(defense.get("pareto"))
    frontier = sequence(pareto.get("frontier"))
    recommended = pareto.get("recommended", mapping(results.get("verdict")).get("recommended_mix"))
    original = mapping(defense.get("original"))
    if original:
        table.add(
            [
                "original",
                MISSING,
                interval(original.get("robustness_vs_attack")),
                MISSING,
                interval(original.get("generalization")),
                rate(1.0) if original.get("generalization") else MISSING,
                "original victim",
            ],
            "original",
        )
    for raw in sequence(defense.get("mixes")):
        mix = mapping(raw)
        status: list[str] = []
        classes: list[str] = []
        if any(same_mix(mix.get("mix"), f) for f in frontier):
            status.append("frontier")
            classes.append("frontier")
        if same_mix(mix.get("mix"), recommended):
            status.append("★ recommended")
            classes.append("recommended")
        table.add(
            [
                mix_label(mix.get("mix")),
                _seeds_text(mix.get("seeds")),
                interval(mix.get("robustness_vs_original_adversary")),
                interval(mix.get("robustness_vs_reattack")),
                interval(mix.get("generalization")),
                interval(mix.get("generalization_retained")),
                status,
            ],
            " ".join(classes),
        )
    facts = [
        ("Attack defended against", plain(defense.get("attack"))),
        ("Method", plain(defense.get("method"))),
        ("Rounds (harden, then re-attack)", plain(defense.get("rounds"))),
        ("Retraining timesteps per round", count(defense.get("timesteps"))),
    ]
    rule = pareto.get("rule")
    target_met = pareto.get("target_met")
    retain = number(pareto.get("retain_target"))
    share = f"at least {percent(retain, 0)} of" if retain is not None else "the target share of"
    if target_met is True:
        target = (
            f"Target met: the recommended mix keeps {share} the original victim's generalization."
        )
    elif target_met is False:
        target = f"Target not met: no mix keeps {share} the original victim's generalization."
    else:
        target = None
    pools = mapping(defense.get("pools"))
    pool_list = [
        (name, [plain(p) for p in sequence(pools.get(key))])
        for key, name in (("training", "Training pool"), ("heldout", "Held-out pool"))
        if key in pools
    ]
    adversaries = [plain(a) for a in sequence(defense.get("adversaries"))]
    return DefenseView(
        True, table, facts, rule if isinstance(rule, str) else None, target, pool_list, adversaries
    )


# --- 6. filmstrip ----------------------------------------------------------------------------


@dataclass
class FilmstripView:
    """PNG frames (base64) of one episode and their captions."""

    ran: bool
    frames: list[str]
    labels: list[str]
    caption: str


_BASE64 = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/=\n\r")


def filmstrip_view(results: Mapping[str, Any]) -> FilmstripView:
    """The frames, keeping only strings that are valid base64 (they go into ``src`` attributes)."""
    film = mapping(results.get("filmstrip"))
    frames = [
        f.replace("\n", "").replace("\r", "")
        for f in sequence(film.get("frames_png_base64"))
        if isinstance(f, str) and f and set(f) <= _BASE64
    ]
    if not frames:
        return FilmstripView(False, [], [], "")
    every = number(film.get("every"))
    labels = [f"step {count(i * every)}" if every else f"frame {i + 1}" for i in range(len(frames))]
    caption = plain(film.get("caption")) if film.get("caption") is not None else ""
    if every:
        caption = f"{caption} (one frame every {count(every)} steps)".strip()
    return FilmstripView(True, frames, labels, caption)


# --- 7. manifest -----------------------------------------------------------------------------


@dataclass
class ManifestView:
    """Versions, spec digest, stage timings, jobs and the full spec."""

    ran: bool
    versions: Table
    digest: str | None
    stages: Table
    jobs: list[str]
    spec_json: str | None
    written: str | None = None


_NOT_VERSIONS = frozenset({"spec", "spec_digest", "jobs", "stages", "written"})


def manifest_view(results: Mapping[str, Any]) -> ManifestView:
    """The reproducibility manifest."""
    manifest = mapping(results.get("manifest"))
    versions = Table(["Component", "Version"], numeric=[False, False])
    stages = Table(["Stage", "Jobs", "Reused", "Wall time (s)"], numeric=[False, True, True, True])
    if not manifest:
        return ManifestView(False, versions, None, stages, [], None)
    for key, value in manifest.items():
        if key not in _NOT_VERSIONS and not isinstance(value, Mapping | list):
            versions.add([str(key), plain(value)])
    total_jobs = total_reused = total_wall = 0.0
    for raw in sequence(manifest.get("stages")):
        stage = mapping(raw)
        stages.add(
            [
                plain(stage.get("name")),
                count(stage.get("jobs")),
                count(stage.get("reused")),
                seconds(stage.get("wall_s")),
            ]
        )
        total_jobs += number(stage.get("jobs")) or 0.0
        total_reused += number(stage.get("reused")) or 0.0
        total_wall += number(stage.get("wall_s")) or 0.0
    if stages.rows:
        stages.add(["total", count(total_jobs), count(total_reused), seconds(total_wall)], "total")
    spec = manifest.get("spec")
    spec_json = None if spec is None else json.dumps(spec, indent=2, default=str)
    digest = manifest.get("spec_digest")
    jobs = [plain(j) for j in sequence(manifest.get("jobs"))]
    written = manifest.get("written")
    return ManifestView(
        True,
        versions,
        plain(digest) if digest else None,
        stages,
        jobs,
        spec_json,
        plain(written) if written else None,
    )
