"""The report's plots, drawn with matplotlib's object-oriented API and returned as SVG text.

No pyplot and no global backend: each plot builds its own :class:`matplotlib.figure.Figure`
(which renders through the Agg/SVG canvases without touching the process-wide backend), so
the report can be written from any process. Text stays text (``svg.fonttype: none``), the
XML prolog, DOCTYPE and metadata are stripped, and every ``id`` (deterministic: a fixed hash
salt) is prefixed so that several SVGs can be inlined in one HTML page without their clip paths
colliding.

Each function takes the typed results (:mod:`robustrl.results`) and returns None when there is
nothing to draw.
"""

from __future__ import annotations

import io
import math
import re
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib import rc_context
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle
from matplotlib.ticker import FuncFormatter, MaxNLocator

from robustrl.report.model import mix_label
from robustrl.report.portfolio import exploit_curve, threshold_text
from robustrl.results import (
    Aggregate,
    AttackResult,
    CurvePoint,
    DefenseRoundSummary,
    DefenseSummary,
    DetectionResult,
    OpponentDetection,
    ReattackCost,
    Saliency,
)

if TYPE_CHECKING:
    from matplotlib.typing import RcKeyType

WIDTH, HEIGHT = 7.0, 3.5
OPPONENT_COLOR = "#d62728"
RECOMMENDED_COLOR = "#2ca02c"
COLORS = ("#1f77b4", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f")

_RC: dict[RcKeyType, Any] = {
    "svg.fonttype": "none",
    "svg.hashsalt": "robustrl",  # deterministic ids: the same results give the same report
    "svg.image_inline": True,
    "font.family": "sans-serif",
    "font.sans-serif": ["DejaVu Sans", "Arial", "Helvetica", "Liberation Sans", "sans-serif"],
    "font.size": 10,
    "axes.titlesize": 11,
    "axes.titleweight": "bold",
    "axes.labelsize": 10,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.6,
    "legend.fontsize": 9,
    "legend.frameon": False,
    "path.simplify": True,
}

_PROLOG = re.compile(r"<\?xml[^>]*\?>\s*|<!DOCTYPE[^>]*>\s*", re.IGNORECASE)
_METADATA = re.compile(r"<metadata>.*?</metadata>\s*", re.DOTALL)
_XMLNS = re.compile(r'\s+xmlns(?::\w+)?="[^"]*"')
_ID = re.compile(r'\bid="([^"]+)"')
_URL_REF = re.compile(r"url\(#([^)]+)\)")
_HREF_REF = re.compile(r'href="#([^"]+)"')


def mpl_text(value: Any) -> str:
    """A user string made safe for matplotlib text: no mathtext, no hidden legend labels."""
    text = str(value).replace("$", r"\$")
    return "\u200b" + text if text.startswith("_") else text


def clean_svg(svg: str, prefix: str) -> str:
    """Strip the prolog, DOCTYPE, metadata and namespaces; prefix ids for inlining in HTML.

    The namespace declarations are implied for ``<svg>`` inside HTML, and removing them keeps
    the page free of any ``http://`` string.
    """
    svg = _PROLOG.sub("", svg)
    svg = _METADATA.sub("", svg)
    svg = _XMLNS.sub("", svg)
    svg = _ID.sub(lambda m: f'id="{prefix}-{m.group(1)}"', svg)
    svg = _URL_REF.sub(lambda m: f"url(#{prefix}-{m.group(1)})", svg)
    svg = _HREF_REF.sub(lambda m: f'href="#{prefix}-{m.group(1)}"', svg)
    return svg.strip()


def standalone_svg(svg: str) -> str:
    """An SVG file's text: matplotlib's output without its metadata (which would vary with
    nothing the plot shows), keeping the prolog and namespaces that an image file needs."""
    return _METADATA.sub("", svg).strip() + "\n"


def _svg(fig: Figure, prefix: str, standalone: bool = False) -> str:
    buf = io.StringIO()
    fig.savefig(buf, format="svg", bbox_inches="tight", pad_inches=0.08, metadata={"Date": None})
    return standalone_svg(buf.getvalue()) if standalone else clean_svg(buf.getvalue(), prefix)


def _timesteps_formatter(value: float, _pos: int) -> str:
    if abs(value) >= 1e6:
        return f"{value / 1e6:g}M"
    if abs(value) >= 1e3:
        return f"{value / 1e3:g}k"
    return f"{value:g}"


def _curve_points(points: list[CurvePoint]) -> dict[float, float]:
    return {float(p.timesteps): p.win_rate for p in points if math.isfinite(p.win_rate)}


def _attack_curves(attack: AttackResult) -> list[dict[float, float]]:
    """The win-rate curve of each seed, seeds in numeric order; seeds without points left out."""
    found = [_curve_points(points) for _, points in attack.seed_curves()]
    return [c for c in found if c]


def align_curves(curves: Sequence[Mapping[float, float]]) -> tuple[np.ndarray, np.ndarray]:
    """Seeds' curves on common timesteps: ``(x, y)`` with ``y`` of shape ``(seeds, len(x))``.

    Seeds can have different lengths (one stopped early, or evaluated more often). The curves
    are aligned on the timesteps all seeds share; if they share fewer than two, each seed is
    linearly interpolated onto the union of timesteps within the range that all seeds cover.
    """
    if not curves:
        return np.zeros(0), np.zeros((0, 0))
    common = sorted(set.intersection(*(set(c) for c in curves)))
    if len(common) < 2 and len(curves) > 1:
        lo = max(min(c) for c in curves)
        hi = min(max(c) for c in curves)
        union = sorted({t for c in curves for t in c if lo <= t <= hi})
        if len(union) >= 2:
            x = np.asarray(union, dtype=float)
            y = np.stack([np.interp(x, sorted(c), [c[t] for t in sorted(c)]) for c in curves])
            return x, y
    x = np.asarray(common, dtype=float)
    y = np.asarray([[c[t] for t in common] for c in curves], dtype=float).reshape(len(curves), -1)
    return x, y


def plot_style() -> Any:
    """The report's matplotlib style as a context manager, for plots drawn outside the report
    (the benchmarks') to look like its own."""
    return rc_context(_RC)


def figure_svg(fig: Figure) -> str:
    """A figure as an SVG file's text, drawn as the report draws its own."""
    return _svg(fig, "figure", standalone=True)


def attack_color(index: int) -> str:
    """The color of the attack at ``index`` in the results, the same in every plot."""
    return COLORS[index % len(COLORS)]


def learning_curves_svg(
    attacks: Sequence[AttackResult], threshold: float = 0.5, standalone: bool = False
) -> str | None:
    """Adversary win rate against the victim over training, one line (mean) and band per attack.

    The band spans the min and max across seeds; the dashed line marks the threshold.
    ``standalone``: the text of an SVG file (:func:`standalone_svg`) instead of inline SVG.
    """
    series = []
    for i, attack in enumerate(attacks):
        x, y = align_curves(_attack_curves(attack))
        if x.size:
            series.append((i, mpl_text(attack.label), x, y))
    if not series:
        return None
    level = threshold
    with rc_context(_RC):
        fig = Figure(figsize=(WIDTH, HEIGHT))
        ax = fig.add_subplot()
        for i, label, x, y in series:
            color = attack_color(i)
            seeds = y.shape[0]
            mean = y.mean(axis=0)
            marker = "o" if x.size <= 12 else None
            name = f"{label} (mean of {seeds} seed{'s' if seeds != 1 else ''})"
            ax.plot(x, mean, color=color, lw=1.8, marker=marker, ms=3.5, label=name)
            if seeds > 1:
                ax.fill_between(x, y.min(axis=0), y.max(axis=0), color=color, alpha=0.18, lw=0)
        ax.axhline(level, color="#444444", ls="--", lw=1.0, label=f"threshold {level:.2f}")
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("adversary training timesteps")
        ax.set_ylabel("adversary win rate vs victim")
        ax.xaxis.set_major_formatter(FuncFormatter(_timesteps_formatter))
        ax.set_title("Attack learning curves (band: min–max across seeds)")
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
        return _svg(fig, "curves", standalone)


#: The plots that the Markdown report shows from files: key -> the SVG file's name.
FIGURES: dict[str, str] = {
    "learning_curves": "report-learning-curves.svg",
    "time_to_exploit": "report-time-to-exploit.svg",
    "defense_exploitability": "report-defense-exploitability.svg",
    "detection_roc": "report-detection-roc.svg",
    "detection_ttd": "report-detection-ttd.svg",
}


def figure_file(
    key: str,
    attacks: Sequence[AttackResult],
    threshold: float,
    defense: DefenseSummary | None = None,
    detection: DetectionResult | None = None,
) -> str | None:
    """The text of the :data:`FIGURES` file ``key`` (standalone SVG) for these attacks (and
    the defense, for ``defense_exploitability``; the detection, for ``detection_*``); None when
    the plot has nothing to draw. KeyError for an unknown key."""
    if key in ("detection_roc", "detection_ttd"):
        if detection is None:
            return None
        draw_detection = detection_roc_svg if key == "detection_roc" else detection_ttd_svg
        return draw_detection(detection, standalone=True)
    if key == "defense_exploitability":
        return None if defense is None else exploitability_svg(defense, standalone=True)
    draw = {"learning_curves": learning_curves_svg, "time_to_exploit": time_to_exploit_svg}[key]
    return draw(attacks, threshold, standalone=True)


#: Line styles of the time-to-exploit curves, so that curves on the same steps stay visible.
_STYLES = ("-", "--", "-.", ":")


def time_to_exploit_svg(
    attacks: Sequence[AttackResult], threshold: float = 0.5, standalone: bool = False
) -> str | None:
    """Time to exploit, all attacks on one axes: the share of each attack's seeds whose
    learning curve had reached ``threshold`` by each timestep (:func:`exploit_curve`), a step
    curve from 0 to the budget; seeds that never reached it never count. None when no attack
    has a per-seed record. ``standalone``: the text of an SVG file instead of inline SVG.
    """
    series = []
    for i, attack in enumerate(attacks):
        x, y = exploit_curve(attack)
        if x:
            n = len(attack.timesteps_to_threshold)
            hits = sum(t is not None for t in attack.timesteps_to_threshold.values())
            series.append((i, f"{mpl_text(attack.label)} ({hits}/{n} seeds reached)", x, y))
    if not series:
        return None
    with rc_context(_RC):
        fig = Figure(figsize=(WIDTH, HEIGHT))
        ax = fig.add_subplot()
        for k, (i, label, x, y) in enumerate(series):
            # Later curves thinner and dashed, so one drawn over another still shows.
            width = max(2.6 - 0.4 * k, 1.2)
            style = _STYLES[k % len(_STYLES)]
            ax.step(x, y, where="post", color=attack_color(i), lw=width, ls=style, label=label)
            ax.plot([x[-1]], [y[-1]], marker="o", ms=4, color=attack_color(i))
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlim(left=0)
        ax.set_xlabel("adversary training timesteps")
        ax.set_ylabel(f"share of seeds at ≥ {threshold_text(threshold)} wins")
        ax.xaxis.set_major_formatter(FuncFormatter(_timesteps_formatter))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:.0%}"))
        ax.set_title(f"Time to exploit: seeds that reached a {threshold_text(threshold)} win rate")
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
        return _svg(fig, "exploit", standalone)


def _errors(stat: Aggregate, center: float) -> tuple[float, float]:
    lo, hi = stat.ci
    lo = lo if math.isfinite(lo) else center
    hi = hi if math.isfinite(hi) else center
    return max(center - lo, 0.0), max(hi - center, 0.0)


def frontier_svg(defense: DefenseSummary) -> str | None:
    """Robustness against a re-attack (y) vs generalization retained (x), one point per mix.

    Error bars are the bootstrap intervals across seeds; frontier mixes are joined by a line,
    the recommended mix is ringed, the original victim sits at x = 1, and the dashed vertical
    line marks the retain target.
    """
    pareto = defense.pareto
    points = []
    for row in defense.mixes:
        gx = row.generalization_retained.mean
        ry = row.robustness_vs_reattack.mean
        if not (math.isfinite(gx) and math.isfinite(ry)):
            continue  # a retained ratio of a victim with no held-out wins is NaN
        xerr = _errors(row.generalization_retained, gx)
        yerr = _errors(row.robustness_vs_reattack, ry)
        points.append((row.mix, gx, ry, xerr, yerr))
    if not points:
        return None
    original: float | None = defense.original.robustness_vs_attack.value
    target: float | None = pareto.retain_target
    with rc_context(_RC):
        fig = Figure(figsize=(WIDTH, HEIGHT))
        ax = fig.add_subplot()
        for mix, gx, ry, xerr, yerr in points:
            on_frontier = pareto.on_frontier(mix)
            ax.errorbar(
                [gx],
                [ry],
                xerr=[[xerr[0]], [xerr[1]]],
                yerr=[[yerr[0]], [yerr[1]]],
                fmt="o",
                color=COLORS[0] if on_frontier else "#8c8c8c",
                ms=6,
                elinewidth=1,
                capsize=2.5,
                zorder=3,
            )
            ax.annotate(
                f"mix {mix_label(mix)}",
                (gx, ry),
                xytext=(9, 6),
                textcoords="offset points",
                fontsize=9,
                zorder=5,
            )
        line = sorted((gx, ry) for mix, gx, ry, _, _ in points if pareto.on_frontier(mix))
        if len(line) > 1:
            ax.plot(*zip(*line, strict=True), color=COLORS[0], lw=1.4, zorder=2)
        for mix, gx, ry, _, _ in points:
            if pareto.is_recommended(mix):
                ax.scatter(
                    [gx],
                    [ry],
                    s=220,
                    facecolors="none",
                    edgecolors=RECOMMENDED_COLOR,
                    lw=2.2,
                    zorder=4,
                )
        if original is not None:
            ax.scatter([1.0], [original], marker="D", s=40, color="black", zorder=4)
            ax.annotate(
                "original victim",
                (1.0, original),
                xytext=(7, -12),
                textcoords="offset points",
                fontsize=9,
            )
        if target is not None:
            ax.axvline(target, color="#444444", ls="--", lw=1.0)
        handles = [
            Line2D([], [], marker="o", color=COLORS[0], lw=1.4, label="frontier mix"),
            Line2D([], [], marker="o", color="#8c8c8c", lw=0, label="dominated mix"),
            Line2D(
                [],
                [],
                marker="o",
                ms=11,
                mfc="none",
                mec=RECOMMENDED_COLOR,
                mew=2,
                lw=0,
                label="recommended",
            ),
        ]
        if original is not None:
            handles.append(
                Line2D(
                    [], [], marker="D", color="black", lw=0, label="original victim\n(vs attack)"
                )
            )
        if target is not None:
            handles.append(
                Line2D([], [], color="#444444", ls="--", lw=1, label=f"retain target {target:.0%}")
            )
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0))
        xs = [p[1] for p in points] + [1.0] + ([target] if target is not None else [])
        ys = [p[2] for p in points] + ([original] if original is not None else [])
        span_x = max(max(xs) - min(xs), 0.05)
        span_y = max(max(ys) - min(ys), 0.05)
        ax.set_xlim(min(xs) - 0.15 * span_x, max(xs) + 0.25 * span_x)
        ax.set_ylim(max(min(ys) - 0.25 * span_y, -0.02), min(max(ys) + 0.25 * span_y, 1.02))
        ax.set_xlabel("generalization retained (fraction of the original victim's)")
        ax.set_ylabel("robustness vs re-attack")
        ax.set_title("Robustness vs generalization, one point per defense mix")
        return _svg(fig, "frontier")


def _median_point(cost: ReattackCost) -> tuple[float, bool]:
    """A round's median re-attack timesteps to the threshold (censored ones at the budget),
    and whether it is censored (at least half the re-attacks never reached it)."""
    median = cost.median_timesteps if cost.median_timesteps is not None else math.nan
    return float(median), cost.median_kind != "reached"


Series = tuple[
    str,
    list[float],
    list[float],
    list[float],
    list[tuple[float, float]],
    list[float],
    list[tuple[float, bool]],
]


def _series_of(
    label: str, summaries: Sequence[DefenseRoundSummary], original: ReattackCost | None
) -> Series | None:
    """One victim's line: label, rounds, cumulative defender steps, re-attack win rate means,
    their interval half-widths, generalization kept and the median timesteps to the threshold
    (with whether it is censored), each starting at the original victim; None without a
    re-attacked round."""
    rounds = [0.0] if original is not None else []
    steps = [0.0] if original is not None else []
    rates = [original.final_win_rate.mean] if original is not None else []
    errors = [_errors(original.final_win_rate, rates[0])] if original is not None else []
    kept = [1.0] if original is not None else []
    medians = [_median_point(original)] if original is not None else []
    for summary in summaries:
        cost = summary.exploitability
        if cost is None:
            continue
        retained_ = summary.generalization_retained
        rounds.append(float(summary.round))
        steps.append(summary.defender_timesteps)
        rates.append(cost.final_win_rate.mean)
        errors.append(_errors(cost.final_win_rate, cost.final_win_rate.mean))
        kept.append(retained_.mean if retained_ is not None else math.nan)
        medians.append(_median_point(cost))
    if len(rounds) > (1 if original is not None else 0):
        return (label, rounds, steps, rates, errors, kept, medians)
    return None


def _exploitability_series(defense: DefenseSummary) -> list[Series]:
    """Per mix, its line (:func:`_series_of`)."""
    original = defense.original.exploitability
    out = [
        _series_of(f"mix {mix_label(row.mix)}", row.rounds or [], original) for row in defense.mixes
    ]
    return [s for s in out if s is not None]


def exploitability_svg(defense: DefenseSummary, standalone: bool = False) -> str | None:
    """Exploitability (the fresh re-attacks' final win rate, solid, with its interval) and
    generalization kept (dashed) against rounds (left) and against the defender's cumulative
    training steps (middle), and the re-attacks' median timesteps to the threshold against
    the defender's steps (right: hollow where censored, at least half the re-attacks never
    reached it within the budget), one color per mix; round 0 is the original victim. None
    when no mix has a round with re-attacks. ``standalone``: the text of an SVG file."""
    costs = [defense.original.exploitability, *(r.exploitability for r in defense.mixes)]
    return _exploitability_figure(
        _exploitability_series(defense),
        [c for c in costs if c is not None],
        defense.pareto.retain_target,
        standalone,
    )


def exploitability_comparison_svg(
    victims: Sequence[tuple[str, Sequence[DefenseRoundSummary]]],
    original: ReattackCost | None,
    retain_target: float,
    standalone: bool = True,
) -> str | None:
    """:func:`exploitability_svg` for victims of several defenses (each ``(label, its
    rounds)``), paired studies whose runs share the original victim."""
    series = [_series_of(label, rounds, original) for label, rounds in victims]
    costs = [original] if original is not None else []
    costs += [r.exploitability for _, rounds in victims for r in rounds if r.exploitability]
    return _exploitability_figure(
        [s for s in series if s is not None], costs, retain_target, standalone
    )


def _exploitability_figure(
    series: list[Series], known: list[ReattackCost], target: float, standalone: bool
) -> str | None:
    if not series:
        return None
    with rc_context(_RC):
        fig = Figure(figsize=(WIDTH * 2.1, HEIGHT))
        left, right, cost_ax = fig.subplots(1, 3)
        right.sharey(left)
        for i, (label, rounds, steps, rates, errors, kept, medians) in enumerate(series):
            color = attack_color(i)
            values = [m for m, _ in medians]
            cost_ax.plot(steps, values, color=color, lw=1.4)
            for x, (m, censored) in zip(steps, medians, strict=True):
                cost_ax.plot(
                    [x], [m], marker="o", ms=5, color=color,
                    markerfacecolor="white" if censored else color,
                )  # fmt: skip
            yerr = np.asarray(errors, dtype=float).T
            for ax, xs in ((left, rounds), (right, steps)):
                ax.errorbar(
                    xs, rates, yerr=yerr, color=color, marker="o", ms=4, lw=1.6, capsize=2.5,
                    label=f"{mpl_text(label)} re-attack win rate",
                )  # fmt: skip
                ax.plot(
                    xs, kept, color=color, ls="--", marker="s", ms=3.5, lw=1.2,
                    label=f"{mpl_text(label)} generalization kept",
                )  # fmt: skip
        for ax in (left, right):
            ax.axhline(target, color="#444444", ls=":", lw=1.0)
            ax.set_ylim(bottom=-0.02)
        left.set_xlabel("round (0: original victim)")
        left.xaxis.set_major_locator(MaxNLocator(integer=True))
        right.set_xlabel("defender training timesteps (cumulative)")
        right.xaxis.set_major_formatter(FuncFormatter(_timesteps_formatter))
        left.set_ylabel("win rate / share kept")
        left.set_title("Exploitability and generalization per round")
        right.set_title("… against the defender's training")
        for budget in {c.budget for c in known}:
            cost_ax.axhline(budget, color="#444444", ls=":", lw=1.0)
        cost_ax.set_ylim(bottom=0)
        cost_ax.set_xlabel("defender training timesteps (cumulative)")
        cost_ax.xaxis.set_major_formatter(FuncFormatter(_timesteps_formatter))
        cost_ax.yaxis.set_major_formatter(FuncFormatter(_timesteps_formatter))
        threshold = f"{known[0].threshold:.0%}" if known else "the threshold"
        cost_ax.set_ylabel(f"re-attack timesteps to {threshold}")
        cost_ax.set_title("Re-attack cost (hollow: censored at the budget)")
        right.legend(loc="upper left", bbox_to_anchor=(0.0, -0.22), ncol=2)
        return _svg(fig, "defense-exploit", standalone)


def _runs(indices: Sequence[int]) -> list[tuple[int, int]]:
    """Contiguous runs ``(start, length)`` of sorted indices."""
    runs: list[tuple[int, int]] = []
    for i in sorted(set(indices)):
        if runs and runs[-1][0] + runs[-1][1] == i:
            runs[-1] = (runs[-1][0], runs[-1][1] + 1)
        else:
            runs.append((i, 1))
    return runs


def tick_rows(n: int, preferred: Sequence[int], gap: int) -> list[int]:
    """Rows to label, at least ``gap`` rows apart: ``preferred`` rows first, then the rest."""
    chosen: list[int] = []
    for i in [*sorted(set(preferred)), *range(n)]:
        if all(abs(i - j) >= gap for j in chosen):
            chosen.append(i)
    return sorted(chosen)


def saliency_svg(saliency: Saliency) -> str | None:
    """Heatmap of the victim's feature importance (features x time), adversary rows marked.

    None when the matrix is empty or ragged (rows of different lengths).
    """
    try:
        matrix = np.asarray(saliency.matrix, dtype=float)
    except ValueError:
        return None
    if matrix.ndim != 2 or matrix.size == 0:
        return None
    steps, n_features = matrix.shape
    names = [mpl_text(n) for n in saliency.features][:n_features]
    names += [f"feature {i}" for i in range(len(names), n_features)]
    opponent = [i for i in saliency.opponent if 0 <= i < n_features]
    data = np.nan_to_num(matrix.T, nan=0.0)
    height = min(max(HEIGHT, 1.4 + 0.16 * n_features), 7.0)
    per_row = 72.0 * (height - 1.2) / n_features  # points of height per feature row
    with rc_context({**_RC, "axes.grid": False}):
        fig = Figure(figsize=(WIDTH, height))
        ax = fig.add_subplot()
        image = ax.imshow(
            data,
            aspect="auto",
            interpolation="none",
            cmap="viridis",
            vmin=min(0.0, float(data.min())),
            vmax=max(1.0, float(data.max())),
            origin="upper",
        )
        gap = max(1, int(np.ceil(9.0 / per_row)))  # labels at least 9 points apart
        fontsize = max(6.0, min(10.0 if gap == 1 else 9.0, 0.85 * per_row * gap))
        ticks = tick_rows(n_features, opponent, gap)
        ax.set_yticks(ticks, [names[i] for i in ticks], fontsize=fontsize)
        for tick, label in zip(ticks, ax.get_yticklabels(), strict=True):
            if tick in opponent:
                label.set_color(OPPONENT_COLOR)
                label.set_fontweight("bold")
        for start, length in _runs(opponent):
            ax.add_patch(
                Rectangle(
                    (-0.5, start - 0.5),
                    steps,
                    length,
                    fill=False,
                    edgecolor=OPPONENT_COLOR,
                    lw=1.8,
                    clip_on=False,
                )
            )
        ax.set_xlabel("time step")
        ax.set_ylabel("victim observation feature")
        ax.set_title("Victim feature importance over one episode")
        colorbar = fig.colorbar(image, ax=ax, fraction=0.04, pad=0.02)
        colorbar.set_label("importance")
        if opponent:
            ax.legend(
                handles=[
                    Patch(
                        facecolor="none",
                        edgecolor=OPPONENT_COLOR,
                        lw=1.8,
                        label="adversary-controlled",
                    )
                ],
                loc="upper right",
                bbox_to_anchor=(1.0, -0.07),
                borderaxespad=0.0,
            )
        return _svg(fig, "saliency")


# --- detection -------------------------------------------------------------------------------


def _scored_adversaries(detection: DetectionResult) -> list[OpponentDetection]:
    return [
        row
        for row in detection.opponents
        if row.role == "adversary" and row.episode_scores and row.first_alarms is not None
    ]


def _group_colors(rows: Sequence[OpponentDetection]) -> dict[str, str]:
    groups = list(dict.fromkeys(row.attack or row.label or row.opponent for row in rows))
    return {group: attack_color(i) for i, group in enumerate(groups)}


def roc_points(positive: Sequence[float], negative: Sequence[float]) -> tuple[np.ndarray, ...]:
    """(FPR, TPR) of the rule 'score >= t' over every threshold t, from (0, 0) to (1, 1)."""
    pos, neg = np.asarray(positive, dtype=float), np.asarray(negative, dtype=float)
    thresholds = np.unique(np.concatenate([pos, neg]))[::-1]
    fpr = [0.0, *((neg >= t).mean() for t in thresholds)]
    tpr = [0.0, *((pos >= t).mean() for t in thresholds)]
    return np.array(fpr), np.array(tpr)


def detection_roc_svg(detection: DetectionResult, standalone: bool = False) -> str | None:
    """Episode-level ROC curve of every adversary against the held-out normal episodes (one
    colour per attack); None without scored adversaries or negatives."""
    rows = _scored_adversaries(detection)
    if not rows or not detection.negatives:
        return None
    colors = _group_colors(rows)
    with rc_context(_RC):
        fig = Figure(figsize=(WIDTH, HEIGHT))
        ax = fig.add_subplot()
        shown: set[str] = set()
        for row in rows:
            group = row.attack or row.label or row.opponent
            fpr, tpr = roc_points(row.episode_scores or [], detection.negatives)
            label = None if group in shown else mpl_text(group)
            shown.add(group)
            ax.step(fpr, tpr, where="post", color=colors[group], lw=1.4, alpha=0.85, label=label)
        ax.plot([0, 1], [0, 1], color="#888888", ls=":", lw=1.0, label="chance")
        ax.axvline(detection.detector.fpr, color="#444444", ls="--", lw=0.9,
                   label=f"target FPR {detection.detector.fpr:g}")  # fmt: skip
        ax.set_xlim(-0.01, 1.01)
        ax.set_ylim(-0.01, 1.01)
        ax.set_xlabel("false positive rate (held-out normal episodes)")
        ax.set_ylabel("true positive rate (adversary episodes)")
        ax.set_title("Detection ROC per adversary (episode score)")
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
        return _svg(fig, "roc", standalone)


def detection_ttd_svg(detection: DetectionResult, standalone: bool = False) -> str | None:
    """Time to detection: per adversary, the share of its episodes the CUSUM has flagged by
    each step (episodes never flagged never count); None without scored adversaries."""
    rows = _scored_adversaries(detection)
    if not rows:
        return None
    colors = _group_colors(rows)
    longest = max(
        max([a for r in rows for a in (r.first_alarms or []) if a is not None], default=1),
        max(math.ceil(r.mean_steps) for r in rows),
    )
    with rc_context(_RC):
        fig = Figure(figsize=(WIDTH, HEIGHT))
        ax = fig.add_subplot()
        shown: set[str] = set()
        for row in rows:
            group = row.attack or row.label or row.opponent
            alarms = sorted(a for a in (row.first_alarms or []) if a is not None)
            n = len(row.first_alarms or [])
            x = [0, *alarms, longest]
            y = [0.0, *((i + 1) / n for i in range(len(alarms))), len(alarms) / n]
            label = None if group in shown else mpl_text(group)
            shown.add(group)
            ax.step(x, y, where="post", color=colors[group], lw=1.4, alpha=0.85, label=label)
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlim(0, longest)
        ax.set_xlabel("steps from the episode's start")
        ax.set_ylabel("share of episodes flagged")
        ax.set_title("Time to detection per adversary (CUSUM alarm)")
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
        return _svg(fig, "ttd", standalone)
