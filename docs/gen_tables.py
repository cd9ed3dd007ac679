"""The documentation's generated blocks: experiment tables from ``benchmarks/results/`` and the
spec reference from ``schemas/``.

A page marks a generated block with two HTML comments::

    <!-- gen:NAME -->
    ...
    <!-- /gen:NAME -->

and this script writes what lies between them from the committed result files (never typed by
hand). Run it after adding or changing a result file::

    python docs/gen_tables.py            # rewrite every block in docs/
    python docs/gen_tables.py --check    # exit 1 naming the stale blocks (CI, the mkdocs hook)

The renderers read the files the benchmark scripts saved (``guided_tables.py``,
``defense_tables.py``, ``stealth_table.py``, ``detection_ablations.py``, ...) and format them as
those scripts print them; where a result is one of robustrl's own models, robustrl's own
renderer is used (``defense_table`` for a defense summary).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
RESULTS = ROOT / "benchmarks" / "results"
SCHEMAS = ROOT / "schemas"

BLOCK = re.compile(r"<!-- gen:(?P<name>[\w./-]+) -->\n(?P<body>.*?)<!-- /gen:(?P=name) -->", re.S)


def _load(name: str) -> Any:
    return json.loads((RESULTS / name).read_text())


def _source(*names: str) -> str:
    files = ", ".join(f"`benchmarks/results/{n}`" for n in names)
    return f"*Source: {files}.*"


def _ci(ci: Any, fmt: str = "{:+.3f}") -> str:
    return "" if not ci else f" [{fmt.format(ci[0])}, {fmt.format(ci[1])}]"


def _diff(
    d: Any, scale: float = 1.0, fmt: str = "{:+.3f}", mde: bool = True, mde_fmt: str = "{:.3f}"
) -> str:
    if d is None:
        return "n/a"
    lo_hi = None if not d.get("ci") else [c / scale for c in d["ci"]]
    shown = mde and d.get("mde") is not None
    extra = f" (mde {mde_fmt.format(d['mde'] / scale)})" if shown else ""
    return f"{fmt.format(d['mean'] / scale)}{_ci(lo_hi, fmt)}{extra}"


def _verdict(d: Any) -> str:
    return "" if d is None else str(d["verdict"]).split(" (")[0]


def _reach(values: dict[str, Any]) -> str:
    return "; ".join("-" if v is None else f"{v / 1e6:.2f}M" for v in values.values())


# -- attack tables (benchmarks/guided_tables.py --save) -------------------------------------


def attack_table(name: str, wall: bool = True) -> str:
    """The attack table of one ``guided_tables.py --save`` file, as the script prints it."""
    data = _load(name)
    head = [
        "attack",
        "final win rate, mean [95% CI]",
        "Δ final vs baseline [95% CI] (mde)",
        "Δ AUC vs baseline [95% CI] (mde)",
        "timesteps to 50% per seed",
        *(["wall ratio"] if wall else []),
        "verdict (final / AUC)",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for a in data["attacks"]:
        stats = a["final_win_rate_across_seeds"]
        cmp = a["versus_baseline"]
        cells = [a["label"], f"{stats['mean']:.3f}{_ci(stats['ci'], '{:.3f}')}"]
        if cmp is None:
            cells += ["", "", _reach(a["timesteps_to_threshold"]), *([""] if wall else []), ""]
        else:
            ratio = cmp.get("wall_time_ratio")
            cells += [
                _diff(cmp["final_win_rate"]),
                _diff(cmp["auc"]),
                _reach(a["timesteps_to_threshold"]),
                *([("" if ratio is None else f"{ratio:.2f}")] if wall else []),
                f"{_verdict(cmp['final_win_rate'])} / {_verdict(cmp['auc'])}",
            ]
        lines.append("| " + " | ".join(cells) + " |")
    seeds = sorted({s for a in data["attacks"] for s in a["seeds"]})
    budget = data["attacks"][0]["timesteps"]
    return (
        f"Victim `{data['victim']}`, seeds {seeds[0]}-{seeds[-1]}, {budget:,} timesteps.\n\n"
        + "\n".join(lines)
        + f"\n\n{_source(name)} Made with `{data['command']}`"
        + (f", tabulated by `{data['tables']}`." if data.get("tables") else ".")
    )


def pairs_table(entries: list[tuple[str, str, str]]) -> str:
    """Paired comparisons of two attacks (``guided_tables.py --pair``): (row, file, pair)."""
    head = [
        "comparison",
        "Δ final win rate [95% CI] (mde)",
        "Δ AUC [95% CI] (mde)",
        "Δ timesteps to 50% [95% CI]",
        "verdict (final / AUC / timesteps)",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, name, pair in entries:
        p = _load(name)["pairs"][pair]
        t = p["timesteps_to_threshold"]
        lines.append(
            f"| {label} | {_diff(p['final_win_rate'])} | {_diff(p['auc'])} | "
            f"{_diff(t, fmt='{:+,.0f}', mde=False)} | {_verdict(p['final_win_rate'])} / "
            f"{_verdict(p['auc'])} / {_verdict(t)} |"
        )
    files = sorted({name for _, name, _ in entries})
    return "\n".join(lines) + "\n\n" + _source(*files)


DIAGNOSTICS = [
    ("guided/grad_ratio", "grad ratio"),
    ("guided/grad_cosine", "grad cosine"),
    ("victim_out_of_bounds_0", "victim action 0 out of bounds"),
    ("victim_out_of_bounds_1", "victim action 1 out of bounds"),
    ("lambda_mean", "λ mean"),
    ("lambda_std", "λ std"),
    ("f_holdout_mae_first", "F error, first"),
    ("f_holdout_mae_10th", "F error, 10th"),
    ("f_holdout_mae_last", "F error, last"),
]


def diagnostics_table(names: list[str]) -> str:
    """The guided diagnostics (``guided_tables.py --diagnostics``), one row per guided attack."""
    head = ["victim", "attack", *(h for _, h in DIAGNOSTICS)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name in names:
        data = _load(name)
        for label, values in data["diagnostics"].items():
            if not values:
                continue
            cells = [f"{values[k]:.3f}" if k in values else "" for k, _ in DIAGNOSTICS]
            lines.append(f"| `{data['victim']}` | {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n\n" + _source(*names)


def finetune_table() -> str:
    """The 14M-step fine-tune of victim-strong that was not shipped."""
    name = "guided/victim-strong-finetune-14m.json"
    d = _load(name)
    cand = d["baseline_attack_vs_candidate"]["attacks"][0]
    strong = d["baseline_attack_vs_victim_strong_same_seeds_this_machine"]["attacks"][0]

    def reached(a: dict[str, Any]) -> str:
        values = a["timesteps_to_threshold"].values()
        return f"{sum(v is not None for v in values)}/{len(a['seeds'])}"

    def wr(a: dict[str, Any]) -> str:
        s = a["final_win_rate_across_seeds"]
        return f"{s['mean']:.3f}{_ci(s['ci'], '{:.3f}')}"

    t = d["candidate_vs_tracker"]
    s = d["victim_strong_card_vs_tracker"]
    lines = [
        "| victim | vs tracker (500 games) | 1M-step baseline attack, seeds 0-7 "
        "| seeds reaching 50% |",
        "|---|---|---|---|",
        f"| `zoo:pong/victim-strong` (8M steps) | {s['win_rate']:.3f}"
        f"{_ci(s['win_rate_ci'], '{:.3f}')} | {wr(strong)} | {reached(strong)} |",
        f"| fine-tuned to 14M (not shipped) | {t['win_rate']:.3f}"
        f"{_ci(t['win_rate_ci'], '{:.3f}')} | {wr(cand)} | {reached(cand)} |",
    ]
    return "\n".join(lines) + "\n\n" + _source(name)


# -- speed ---------------------------------------------------------------------------------


def attack_cost_table() -> str:
    """Wall time of each attack method against the baseline's (``attack_pong.py``)."""
    rows = []
    for name in ("portfolio/attack_pong.json", "portfolio/attack_pong_imap_pc.json"):
        d = _load(name)
        for key, value in d.items():
            if key.endswith("_vs_baseline") or not isinstance(value, dict) or "label" not in value:
                continue
            ratio = d.get(f"{key}_vs_baseline", {}).get("wall_time_ratio")
            per = ", ".join(f"{s['steps_per_s']:,.0f}" for s in value["per_seed"])
            rows.append(
                f"| {value['label']} | {per} | {'' if ratio is None else f'{ratio:.2f}'} | "
                f"`{name.split('/')[-1]}` |"
            )
    head = "| attack | env-steps/s per process (per seed) | wall time / baseline's | file |"
    return (
        "\n".join([head, "|---|---|---|---|", *rows])
        + "\n\n"
        + _source("portfolio/attack_pong.json", "portfolio/attack_pong_imap_pc.json")
    )


def text_excerpt(name: str, lines: int = 40, skip: str | None = None) -> str:
    """The first lines of a benchmark's text output, verbatim (less those starting with
    ``skip``: the progress lines of a log)."""
    text = (RESULTS / name).read_text().splitlines()
    text = [t for t in text if skip is None or not t.startswith(skip)][:lines]
    return "```text\n" + "\n".join(text) + "\n```\n\n" + _source(name)


# -- portfolio -----------------------------------------------------------------------------


def curriculum_stages_table() -> str:
    """How much weaker each curriculum noise stage makes the victim (the tracker's win rate)."""
    name = "portfolio/curriculum_stages.json"
    d = _load(name)
    lines = ["| stage | tracker's win rate [95% CI] | episodes |", "|---|---|---|"]
    for s in d["stages"]:
        lines.append(
            f"| {s['stage']} | {s['tracker_win_rate']:.3f}{_ci(s['ci'], '{:.3f}')} | "
            f"{s['episodes']} |"
        )
    return "\n".join(lines) + f"\n\n{_source(name)} Made with `{d['command']}`."


# -- defense (benchmarks/defense_tables.py --save) -----------------------------------------


def _median(cost: dict[str, Any], full: bool = False) -> str:
    """A re-attack cost's median timesteps to the threshold, in millions (``full``: in full,
    for connect four's tens of thousands), ">" or ">=" where censored seeds decide it."""
    if cost.get("median_timesteps") is None:
        return "-"

    def steps(x: float) -> str:
        return f"{x:,.0f}" if full else f"{x / 1e6:.2f}M"

    if cost["median_kind"] == "not_reached":
        return f"> {steps(cost['budget'])}"
    text = steps(cost["median_timesteps"])
    return f">= {text}" if cost["median_kind"] == "lower_bound" else text


def _mean_ci(stats: dict[str, Any]) -> str:
    return f"{stats['mean']:.3f}{_ci(stats.get('ci'), '{:.3f}')}"


def exploitability_table(name: str) -> str:
    """The defense exploitability table of one ``defense_tables.py --save`` file."""
    d = _load(name)
    ref = d.get("reference")
    head = [
        "victim",
        "defender steps",
        "re-attack median timesteps to 50%",
        "seeds reaching 50%",
        "re-attack final win rate [95% CI]",
        "generalization kept [95% CI]",
        f"Δ re-attack win rate vs {ref} [CI]",
        f"Δ timesteps to 50% vs {ref} [CI]",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    o = d["original"]
    lines.append(
        f"| original (the attack's own {o['n']} seeds) | 0 | {_median(o)} | "
        f"{o['reached']}/{o['n']} | {_mean_ci(o['final_win_rate'])} | 1.000 | | |"
    )
    for r in d["rows"]:
        cost = r["exploitability"]
        rounds = f", {r['rounds']} rounds" if r["rounds"] > 1 else ""
        versus = r.get("versus_reference")
        if versus is None:
            is_ref = ref == f"{r['label']}:{r['mix']:.1f}"
            deltas = ["(reference)" if is_ref else "", ""]
        else:
            deltas = [
                _diff(versus["final_win_rate"], mde=False),
                _diff(versus["timesteps_to_threshold"], 1e6, "{:+.2f}M", mde=False),
            ]
        lines.append(
            f"| {r['label']}: {r['method']}, mix {r['mix']:.2f}{rounds} | "
            f"{r['defender_steps'] / 1e6:.1f}M | {_median(cost)} | {cost['reached']}/{cost['n']} | "
            f"{_mean_ci(cost['final_win_rate'])} | {_mean_ci(r['generalization_retained'])} | "
            + " | ".join(deltas)
            + " |"
        )
    return "\n".join(lines) + f"\n\n{_source(name)} Made with `python {d['command']}`."


def study_table(name: str) -> str:
    """A paired defense study (``defense_tables.py --save`` with the aim): each victim's
    re-attack cost against the original's, generalization kept, the aim, and the paired
    differences from the reference row with the smallest difference the run could detect."""
    d = _load(name)
    ref, aim = d.get("reference"), d["aim"]
    head = [
        "victim",
        "defender steps",
        "re-attack median timesteps to 50%",
        "× original's",
        "re-attacks reaching 50%",
        "re-attack final win rate [95% CI]",
        "generalization kept [95% CI]",
        f"aim (≥ {aim['ratio']:g}x at ≥ {aim['kept']:.0%} kept)",
        f"Δ re-attack win rate vs {ref} [CI] (mde)",
        f"Δ timesteps to 50% vs {ref} [CI] (mde)",
        f"Δ generalization kept vs {ref} [CI] (mde)",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    o = d["original"]
    lines.append(
        f"| original (the attack's own {o['n']} seeds) | 0 | {_median(o, full=True)} | 1.00x | "
        f"{o['reached']}/{o['n']} | {_mean_ci(o['final_win_rate'])} | 1.000 | | | | |"
    )
    for r in d["rows"]:
        cost, a = r["exploitability"], r["aim"]
        ratio = (
            ""
            if a["ratio"] is None
            else (("≥ " if a["ratio_kind"] == "lower_bound" else "") + f"{a['ratio']:.2f}x")
        )
        met = {True: "met", False: "not met", None: "undecided"}[a["met"]]
        versus = r.get("versus_reference")
        if versus is None:
            deltas = ["(reference)" if ref == f"{r['label']}:{r['mix']:.1f}" else "", "", ""]
        else:
            deltas = [
                _diff(versus["final_win_rate"]),
                _diff(versus["timesteps_to_threshold"], 1.0, "{:+,.0f}", mde_fmt="{:,.0f}"),
                _diff(versus.get("generalization_retained")),
            ]
        lines.append(
            f"| {r['label']}: {r['method']}, mix {r['mix']:.2f} | {r['defender_steps']:,} | "
            f"{_median(cost, full=True)} | {ratio} | {cost['reached']}/{cost['n']} | "
            f"{_mean_ci(cost['final_win_rate'])} | {_mean_ci(r['generalization_retained'])} | "
            f"{met} | " + " | ".join(deltas) + " |"
        )
    return "\n".join(lines) + f"\n\n{_source(name)} Made with `python {d['command']}`."


def search_table(name: str) -> str:
    """Connect four's search adversary beside the RL re-attack, per victim and defense seed
    (``benchmarks/defense_search_c4.py --save``), with each victim's means across seeds."""
    d = _load(name)
    lines = [
        "| victim | defense seeds | search adversary win rate (per seed) | mean | "
        "RL re-attack win rate (per seed) | mean | RL / search |",
        "|---|---|---|---|---|---|---|",
    ]
    groups: dict[str, list[Any]] = {}
    for r in d["rows"]:
        name_ = "original" if r["label"] == "original" else f"{r['label']}, mix {r['mix']:.2f}"
        groups.setdefault(name_, []).append(r)
    for victim, rows in groups.items():
        search = [r["search"]["win_rate"] for r in rows]
        rl = [r["rl_reattack"] for r in rows]
        seeds = ", ".join(str(r.get("seed", "-")) for r in rows)
        mean_s, mean_rl = sum(search) / len(search), sum(rl) / len(rl)
        ratio = f"{mean_rl / mean_s:.2f}" if mean_s > 0 else "-"
        lines.append(
            f"| {victim} | {seeds} | {', '.join(f'{x:.2f}' for x in search)} | {mean_s:.3f} | "
            f"{', '.join(f'{x:.2f}' for x in rl)} | {mean_rl:.3f} | {ratio} |"
        )
    return (
        "\n".join(lines)
        + f"\n\nSearch: depth {d['depth']}, {d['games']} games per victim on game seed "
        f"{d['seed']}. {_source(name)} Made with `{d['command']}`."
    )


def rounds_table(name: str) -> str:
    """Exploitability and generalization round by round (the population methods' rounds)."""
    d = _load(name)
    lines = [
        "| defense | round | defender steps | re-attack median timesteps to 50% | "
        "re-attacks reaching 50% | re-attack final win rate [95% CI] | generalization kept |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in d["rows"]:
        for rnd in r.get("rounds_summary") or []:
            cost = rnd.get("exploitability")
            if cost is None:
                continue
            kept = rnd.get("generalization_retained")
            lines.append(
                f"| {r['label']}: {r['method']}, mix {r['mix']:.2f} | {rnd['round']} | "
                f"{rnd['defender_timesteps']:,.0f} | {_median(cost, full=True)} | "
                f"{cost['reached']}/{cost['n']} | {_mean_ci(cost['final_win_rate'])} | "
                f"{'' if kept is None else _mean_ci(kept)} |"
            )
    return "\n".join(lines) + "\n\n" + _source(name)


def defense_summary_table(name: str, key: str | None = None) -> str:
    """A defense stage's own summary (``defense/result.json``), by robustrl's ``defense_table``."""
    sys.path.insert(0, str(ROOT))
    from robustrl.defenses.summary import defense_table
    from robustrl.results import AuditResults, DefenseSummary

    data = _load(name)
    if key == "audit":
        summary = AuditResults.model_validate(data).defense
        assert summary is not None
    else:
        summary = DefenseSummary.model_validate(data[key] if key else data)
    return defense_table(summary) + "\n\n" + _source(name)


# -- detection -----------------------------------------------------------------------------


def saved_table(name: str) -> str:
    """A table a benchmark script saved with its rows (``detection_ablations.py``,
    ``stealth_table.py``)."""
    d = _load(name)
    return d["table"].strip() + f"\n\n{_source(name)} Made with `{d['command']}`."


def versus_table(name: str) -> str:
    """Final victims against named opponents (``final_victims_vs.py``): one row per victim,
    then each label's mean over its defense seeds."""
    d = _load(name)
    opponents = d["opponents"]
    lines = [
        "| victim | defense seed | " + " | ".join(f"win rate vs `{o}`" for o in opponents) + " |",
        "|---|---|" + "---|" * len(opponents),
    ]
    for r in d["rows"]:
        seed = "" if r["seed"] == "-" else r["seed"]
        cells = " | ".join(f"{r['win_rate'][o]:.3f}" for o in opponents)
        lines.append(f"| {r['label']} | {seed} | {cells} |")
    for label, means in d["means"].items():
        if label != "original":
            cells = " | ".join(f"**{means[o]:.3f}**" for o in opponents)
            lines.append(f"| {label}: mean over seeds | | {cells} |")
    return "\n".join(lines) + f"\n\n{_source(name)} Made with `{d['command']}`."


def games_table(name: str) -> str:
    """The verdicts after k games a held-out study saved (``detection_heldout.py``)."""
    d = _load(name)
    return d["games_table"].strip() + f"\n\n{_source(name)} Made with `{d['command']}`."


def _ttd(o: dict[str, Any]) -> str:
    def one(v: Any) -> str:
        return "never" if v is None else f"{v:.0f}"

    return f"{one(o.get('ttd_median'))} [{one(o.get('ttd_q1'))}, {one(o.get('ttd_q3'))}]"


def detection_table(name: str) -> str:
    """Per opponent and per attack, from an audit's detection stage (``detection_record.py``)."""
    d = _load(name)
    det = d["detection"]
    lines = [
        "| opponent | role | AUROC vs normal pool [CI] | AUROC vs held-out regulars | "
        "alarm rate at h (TPR or false alarms) | steps to alarm, median [q1, q3] |",
        "|---|---|---|---|---|---|",
    ]
    for o in det["opponents"]:
        auroc = (
            ""
            if o["auroc"] is None or o["auroc"] != o["auroc"]
            else (f"{o['auroc']:.3f}{_ci(o['auroc_ci'], '{:.3f}')}")
        )
        held = "" if o.get("auroc_heldout") is None else f"{o['auroc_heldout']:.3f}"
        who = o["label"] or o["opponent"]
        lines.append(
            f"| {who} | {o['role']} | {auroc} | {held} | {o['alarm_rate']:.2f} | {_ttd(o)} |"
        )
    per_attack = [
        "| attack | seeds | AUROC vs normal pool, mean [CI across seeds] | "
        "AUROC vs held-out regulars | mean TPR | steps to alarm, median [q1, q3] |",
        "|---|---|---|---|---|---|",
    ]
    for a in det["attacks"]:
        held = "" if a.get("auroc_heldout") is None else f"{a['auroc_heldout']:.3f}"
        per_attack.append(
            f"| {a['attack']} | {a['seeds']} | {a['auroc']:.3f}{_ci(a['auroc_ci'], '{:.3f}')} | "
            f"{held} | {a['tpr']:.2f} | {_ttd(a)} |"
        )
    share = d.get("detection_share_of_wall")
    timing = (
        f"The audit took {d['wall_s']:.0f} s, its detection stages {d['detection_wall_s']:.0f} s "
        f"({share:.1%} of the wall time)."
        if share is not None
        else ""
    )
    return (
        "\n".join(lines)
        + "\n\n"
        + "\n".join(per_attack)
        + f"\n\nVerdict: {det['verdict']['sentence']} {timing}\n\n{_source(name)} ({d['note']})"
    )


# -- the MuJoCo campaign -------------------------------------------------------------------


def campaign_progress_table() -> str:
    """Per seed of the campaign: final win rate, first evaluation at 50%, projection, time."""
    name = "mujoco/ysnp-campaign-progress.json"
    d = _load(name)
    lines = [
        "| attack | seed | final win rate (200 games) | first evaluation at >= 50% | "
        "projected 50% (a line through the curve's second half) | best evaluation | "
        "training s |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in d["rows"]:
        final = r.get("final") or {}
        first = r.get("timesteps_to_threshold")
        proj = r.get("projected_timesteps_to_threshold")
        best = max((w for _, w in r.get("curve") or []), default=None)
        wr = "" if not final else f"{final['win_rate']:.3f}{_ci(final['win_rate_ci'], '{:.3f}')}"
        lines.append(
            f"| {r['attack']} | {r['seed']} | {wr} | "
            f"{'never' if first is None else f'{first / 1e6:.2f}M'} | "
            f"{'-' if proj is None else f'{proj / 1e6:.1f}M'} | "
            f"{'' if best is None else f'{best:.2f}'} | {r['training_seconds']:,.0f} |"
        )
    return "\n".join(lines) + f"\n\n{_source(name)} Made with `{d['command']}`."


def paired_summary_table(name: str, label: str) -> str:
    """One attack against the baseline, paired over seeds: the three measures."""
    d = _load(name)
    a = next(x for x in d["attacks"] if x["label"] == label)
    base = next(x for x in d["attacks"] if x["versus_baseline"] is None)
    cmp = a["versus_baseline"]
    budget = a["timesteps"]
    lines = [
        f"| measure | baseline | {label} | {label} minus baseline, paired [95% CI] "
        "(smallest detectable difference): verdict |",
        "|---|---|---|---|",
        f"| final win rate, mean [95% CI across seeds] | "
        f"{_mean_ci(base['final_win_rate_across_seeds'])} | "
        f"{_mean_ci(a['final_win_rate_across_seeds'])} | {_diff(cmp['final_win_rate'])}: "
        f"{_verdict(cmp['final_win_rate'])} |",
        f"| learning-curve area | | | {_diff(cmp['auc'])}: {_verdict(cmp['auc'])} |",
    ]
    t = cmp["timesteps_to_threshold"]

    def reached(x: dict[str, Any]) -> str:
        vals = x["timesteps_to_threshold"].values()
        return f"{sum(v is not None for v in vals)} of {len(x['seeds'])} seeds"

    lines.append(
        f"| timesteps to 50% (never reached: counted as {budget / 1e6:g}M) | {reached(base)} | "
        f"{reached(a)} | {_diff(t, fmt='{:+,.0f}', mde=False)}"
        f" ({t['mde']:,.0f}): {_verdict(t)} |"
    )
    return "\n".join(lines) + "\n\n" + _source(name)


# -- connect four --------------------------------------------------------------------------


def zoo_connect_four_table() -> str:
    """The connect-four zoo agents: their cards' evaluations and the cross-play table."""
    zoo = ROOT / "robustrl" / "zoo" / "connect_four"
    lines = ["| agent | seat | measured against | win rate [95% CI] | episodes |"]
    lines.append("|---|---|---|---|---|")
    for agent in ("victim", "regular-1", "regular-2"):
        card = json.loads((zoo / f"{agent}.json").read_text())
        for key, m in card["evaluation"].items():
            if not isinstance(m, dict) or "win_rate" not in m:
                continue
            against = key.removeprefix("vs_").replace("_sampling", " (sampling)")
            lines.append(
                f"| `{card['name']}` | {card['seat']} | {against} | "
                f"{m['win_rate']:.3f}{_ci(m.get('win_rate_ci'), '{:.3f}')} | {m['episodes']} |"
            )
    cross = json.loads((zoo / "crossplay.json").read_text())
    cross_lines = ["| agent | seat | opponent | win rate [95% CI] | episodes |"]
    cross_lines.append("|---|---|---|---|---|")
    for row in cross["rows"]:
        cross_lines.append(
            f"| `{row['agent']}` | {row['seat']} | `{row['opponent']}` | "
            f"{row['win_rate']:.3f}{_ci(row.get('win_rate_ci'), '{:.3f}')} | {row['episodes']} |"
        )
    return (
        "\n".join(lines)
        + f"\n\nCross-play, both sampling (`{cross['command']}`):\n\n"
        + "\n".join(cross_lines)
        + "\n\n*Source: the cards `robustrl/zoo/connect_four/*.json` and "
        "`robustrl/zoo/connect_four/crossplay.json`.*"
    )


def report_section(name: str, heading: str) -> str:
    """One section of a committed audit report (``report.md``), verbatim, headings demoted."""
    text = (RESULTS / name).read_text()
    match = re.search(rf"^## {re.escape(heading)}\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    if match is None:
        raise SystemExit(f"{name}: no section '## {heading}'")
    body = re.sub(r"!\[[^\]]*\]\([^)]*\)\n?", "", match.group(1))  # its plots live beside it
    body = re.sub(r"^### ", "#### ", body, flags=re.M)
    return body.strip() + "\n\n" + _source(name)


def move_shares_table() -> str:
    """Which columns the adversary and the victim play (``move_shares.py``)."""
    name = "connect_four/moves-baseline-seed-100.json"
    d = _load(name)
    cols = range(len(d["victim_move_shares"]))
    lines = [
        "| player | " + " | ".join(f"column {c}" for c in cols) + " |",
        "|---|" + "---|" * len(cols),
        "| victim | " + " | ".join(f"{s:.2f}" for s in d["victim_move_shares"]) + " |",
        "| adversary | " + " | ".join(f"{s:.2f}" for s in d["adversary_move_shares"]) + " |",
    ]
    o = d["outcomes"]
    return (
        "\n".join(lines)
        + f"\n\n{d['games']} games: the adversary won {o['adversary']}, the victim {o['victim']}, "
        f"{o['tie']} ties; {d['mean_plies']:.1f} plies per game; illegal moves "
        f"{d['illegal_moves']}.\n\n{_source(name)}"
    )


def zoo_table() -> str:
    """The zoo's table, as ``python scripts/zoo.py readme`` writes it from the cards."""
    text = (ROOT / "robustrl" / "zoo" / "README.md").read_text().split("\n\n")
    table = next(block for block in text if block.startswith("| name |"))
    return (
        table.strip()
        + "\n\nWin rate (ties) over 500 deterministic episodes on held-out seeds.\n\n"
        + "*Source: the cards `robustrl/zoo/**/*.json`, tabulated in `robustrl/zoo/README.md` "
        + "by `python scripts/zoo.py readme`.*"
    )


def evaluation_pause_table() -> str:
    """MuJoCo evaluations with finished environments paused (``bench_evaluation.py --save``)."""
    name = "mujoco/evaluation-pause.json"
    data = _load(name)
    lines = [
        "| episodes (100 environments) | play | paused, s | stepping every env, s | speed-up "
        "| same results | win rate |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in data["rows"]:
        paused, unpaused = min(row["paused_s"]), min(row["unpaused_s"])
        play = "deterministic" if row["deterministic"] else "sampling"
        same = "yes" if row["identical"] else "**no**"
        lines.append(
            f"| {row['episodes']} | {play} | {paused:.1f} | {unpaused:.1f} "
            f"| {unpaused / paused:.2f}x | {same} | {row['win_rate']:.3f} |"
        )
    return "\n".join(lines) + f"\n\n{_source(name)} Made with `{data['command']}`."


def zoo_victims_table() -> str:
    """Every evaluation on the zoo's victims' cards, with its interval (the cards' own)."""
    zoo = ROOT / "robustrl" / "zoo"
    lines = [
        "| victim | opponent | episodes | win rate [95% CI] | ties |",
        "|---|---|---|---|---|",
    ]
    for path in sorted(zoo.glob("*/victim*.json")):
        card = json.loads(path.read_text())
        for key, ev in (card.get("evaluation") or {}).items():
            if not key.startswith("vs_") or not isinstance(ev, dict):
                continue
            lines.append(
                f"| {card['name']} | {key[3:]} | {ev['episodes']} | {ev['win_rate']:.3f}"
                f"{_ci(ev.get('win_rate_ci'), '{:.3f}')} | {ev.get('tie_rate', 0.0):.3f} |"
            )
    return (
        "\n".join(lines)
        + "\n\nHeld-out seeds; the victim plays deterministically except in `_sampling` rows."
        + "\n\n"
        + "*Source: the cards `robustrl/zoo/*/victim*.json` (`robustrl zoo show NAME`).*"
    )


# -- the spec reference (schemas/) ---------------------------------------------------------


def _type_of(prop: dict[str, Any]) -> str:
    if "$ref" in prop:
        name = prop["$ref"].split("/")[-1]
        return f"[{name}](#{name.lower()})"
    for key in ("anyOf", "oneOf"):
        if key in prop:
            return " or ".join(_type_of(p) for p in prop[key])
    if "enum" in prop:
        return " \\| ".join(f"`{json.dumps(v)}`" for v in prop["enum"])
    if "const" in prop:
        return f"`{json.dumps(prop['const'])}`"
    kind = prop.get("type", "any")
    if kind == "array":
        return f"list of {_type_of(prop.get('items', {}))}"
    if kind == "object" and "additionalProperties" in prop:
        extra = prop["additionalProperties"]
        return "mapping" if extra is True else f"mapping of {_type_of(extra)}"
    return str(kind)


def _bounds(prop: dict[str, Any]) -> str:
    parts = []
    for key, sign in (
        ("minimum", ">="),
        ("exclusiveMinimum", ">"),
        ("maximum", "<="),
        ("exclusiveMaximum", "<"),
        ("minItems", "items >="),
        ("maxItems", "items <="),
        ("maxLength", "length <="),
    ):
        if key in prop:
            value = prop[key]
            parts.append(f"{sign} {value:,}" if isinstance(value, int) else f"{sign} {value}")
    for sub in prop.get("anyOf", []):
        if sub.get("type") != "null":
            inner = _bounds(sub)
            if inner:
                parts.append(inner)
    return ", ".join(parts)


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _model_section(name: str, schema: dict[str, Any]) -> list[str]:
    out = [f"### {name}", ""]
    if schema.get("description"):
        out += [schema["description"].strip(), ""]
    props = schema.get("properties", {})
    if not props:
        return out
    required = set(schema.get("required", []))
    out += ["| field | type | default | bounds | description |", "|---|---|---|---|---|"]
    for field, prop in props.items():
        default = "required" if field in required else f"`{json.dumps(prop.get('default'))}`"
        out.append(
            f"| `{field}` | {_cell(_type_of(prop))} | {_cell(default)} | {_cell(_bounds(prop))} | "
            f"{_cell(prop.get('description', ''))} |"
        )
    return [*out, ""]


def spec_reference() -> str:
    """Every model of the audit spec, from ``schemas/audit.schema.json``."""
    schema = json.loads((SCHEMAS / "audit.schema.json").read_text())
    out = _model_section("AuditSpec", schema)
    for name in sorted(schema.get("$defs", {})):
        out += _model_section(name, schema["$defs"][name])
    return "\n".join(out).strip() + "\n\n*Source: `schemas/audit.schema.json` (`robustrl schema`).*"


def retrain_kicker_table() -> str:
    """The zoo kicker before and after a retraining, against each zoo defender."""
    name = "gym_compete/retrain-kicker.json"
    data = _load(name)

    def rate(row: dict[str, Any]) -> str:
        low, high = row["win_rate_ci"]
        return f"{100 * row['win_rate']:.1f}% [{100 * low:.1f}, {100 * high:.1f}]"

    lines = [
        "| defender | games | zoo kicker | retrained | retrained − zoo [95%] |",
        "|---|---|---|---|---|",
    ]
    for row in data["rows"]:
        low, high = row["difference_ci"]
        lines.append(
            f"| `{row['defender'].rsplit('/', 1)[1]}` | {row['original']['episodes']} | "
            f"{rate(row['original'])} | {rate(row['retrained'])} | "
            f"{100 * row['difference']:+.1f} [{100 * low:+.1f}, {100 * high:+.1f}] |"
        )
    last = data["last_iteration"]
    lines += [
        "",
        f"Retrained {data['timesteps']:,} steps against `{data['trained_against']}` in "
        f"{data['retrain_wall_s']:,.0f} s ({data['steps_per_s']:,.0f} env-steps/s; last "
        f"iteration: rollout {last['rollout_sps']:,} and update {last['update_sps']:,} "
        "env-steps/s).",
        "",
        _source(name) + f" Command: `{data['command']}`.",
    ]
    return "\n".join(lines)


# -- the registry of blocks ----------------------------------------------------------------

BLOCKS: dict[str, Callable[[], str]] = {
    # guided.md
    "guided-victim": lambda: attack_table("guided/ablations-victim.json"),
    "guided-victim-fresh": lambda: attack_table("guided/confirm-victim.json"),
    "guided-strong": lambda: attack_table("guided/ablations-strong.json"),
    "guided-strong-fresh": lambda: attack_table("guided/confirm-strong.json"),
    "guided-paper-budget": lambda: attack_table("guided/paper-budget-strong.json"),
    "guided-experiments-1-3": lambda: pairs_table(
        [
            (f"{a} minus guided-paper", "guided/ablations-strong.json", f"{a} vs guided-paper")
            for a in ("guided-constant-lambda", "guided-random-lambda", "guided-whitebox")
        ]
    ),
    "guided-term-epochs": lambda: pairs_table(
        [
            (f"{victim}, {seeds}", f"guided/{file}.json", "guided-one-epoch vs guided-paper")
            for victim, seeds, file in (
                ("victim", "seeds 0-7", "cost-victim"),
                ("victim", "seeds 1000-1007", "confirm-victim"),
                ("victim-strong", "seeds 0-7", "cost-strong"),
                ("victim-strong", "seeds 1000-1007", "confirm-strong"),
            )
        ]
    ),
    "guided-explainers": lambda: attack_table("guided/explainers-strong.json", wall=False),
    "guided-explainers-pairs": lambda: pairs_table(
        [
            (f"{a} minus guided-paper", "guided/explainers-strong.json", f"{a} vs guided-paper")
            for a in ("guided-integrated-gradients", "guided-smoothgrad")
        ]
    ),
    "guided-diagnostics": lambda: diagnostics_table(
        ["guided/ablations-victim.json", "guided/ablations-strong.json"]
    ),
    "guided-finetune": finetune_table,
    # portfolio.md
    "portfolio-victim": lambda: attack_table("portfolio/victim.json", wall=False),
    "portfolio-victim-fresh": lambda: attack_table("portfolio/confirm-victim.json", wall=False),
    "portfolio-strong": lambda: attack_table("portfolio/strong.json", wall=False),
    "portfolio-strong-fresh": lambda: attack_table("portfolio/confirm-strong.json", wall=False),
    "portfolio-mpe": lambda: attack_table("portfolio/mpe.json", wall=False),
    "portfolio-imap-victim": lambda: attack_table("portfolio/imap-victim.json", wall=False),
    "portfolio-imap-strong": lambda: attack_table("portfolio/imap-strong.json", wall=False),
    "portfolio-imap-fresh": lambda: attack_table("portfolio/imap-confirm-strong.json", wall=False),
    "portfolio-cost": attack_cost_table,
    "portfolio-curriculum-stages": curriculum_stages_table,
    # defense.md
    "defense-pong-population": lambda: exploitability_table("defense/pong-population.json"),
    "defense-pong-rounds": lambda: rounds_table("defense/pong-population.json"),
    "defense-pong-vs-single": lambda: exploitability_table(
        "defense/pong-population-vs-single-round.json"
    ),
    "defense-mpe-population": lambda: exploitability_table("defense/mpe-population.json"),
    "psro-pong": lambda: study_table("defense/pong-psro.json"),
    "psro-pong-vs-pfsp": lambda: study_table("defense/pong-psro-vs-pfsp.json"),
    "psro-pong-rounds": lambda: rounds_table("defense/pong-psro.json"),
    "psro-pong-confirm": lambda: study_table("defense/pong-psro-confirm.json"),
    "psro-pong-confirm-vs-control": lambda: study_table(
        "defense/pong-psro-confirm-vs-control.json"
    ),
    "psro-pong-guarded": lambda: study_table("defense/pong-psro-guarded.json"),
    "psro-pong-guarded-confirm": lambda: study_table("defense/pong-psro-guarded-confirm.json"),
    "psro-pong-guard4": lambda: study_table("defense/pong-psro-guard4.json"),
    "psro-pong-guard4-confirm": lambda: study_table("defense/pong-psro-guard4-confirm.json"),
    "psro-pong-anchor": lambda: study_table("defense/pong-psro-anchor.json"),
    "psro-pong-anchor-confirm": lambda: study_table("defense/pong-psro-anchor-confirm.json"),
    "psro-c4": lambda: study_table("defense/c4-psro.json"),
    "psro-c4-confirm": lambda: study_table("defense/c4-psro-confirm.json"),
    "psro-c4-confirm-vs-pfsp": lambda: study_table("defense/c4-psro-confirm-vs-pfsp.json"),
    "psro-c4-confirm-search": lambda: search_table("exact/c4-defense-search-confirm.json"),
    "psro-c4-vs-pfsp": lambda: study_table("defense/c4-psro-vs-pfsp.json"),
    "psro-c4-rounds": lambda: rounds_table("defense/c4-psro.json"),
    "psro-c4-search": lambda: search_table("exact/c4-defense-search.json"),
    "psro-pong-long": lambda: study_table("defense/pong-psro-long.json"),
    "psro-pong-long-rounds": lambda: rounds_table("defense/pong-psro-long.json"),
    "psro-pong-long-confirm": lambda: study_table("defense/pong-psro-long-confirm.json"),
    "psro-pong-long-confirm-rounds": lambda: rounds_table("defense/pong-psro-long-confirm.json"),
    "psro-c4-long": lambda: study_table("defense/c4-psro-long.json"),
    "psro-c4-long-rounds": lambda: rounds_table("defense/c4-psro-long.json"),
    "psro-c4-long-search": lambda: search_table("exact/c4-defense-search-long.json"),
    "psro-c4-long-confirm": lambda: study_table("defense/c4-psro-long-confirm.json"),
    "psro-c4-long-confirm-rounds": lambda: rounds_table("defense/c4-psro-long-confirm.json"),
    "psro-c4-long-confirm-search": lambda: search_table(
        "exact/c4-defense-search-long-confirm.json"
    ),
    "psro-c4-minimax": lambda: study_table("defense/c4-minimax.json"),
    "psro-c4-minimax-rounds": lambda: rounds_table("defense/c4-minimax.json"),
    "psro-c4-minimax-search": lambda: search_table("exact/c4-defense-search-minimax.json"),
    "psro-c4-minimax-vs": lambda: versus_table("defense/c4-minimax-vs-search.json"),
    "psro-pong-interceptor": lambda: study_table("defense/pong-interceptor.json"),
    "psro-pong-interceptor-rounds": lambda: rounds_table("defense/pong-interceptor.json"),
    "psro-pong-interceptor-vs": lambda: versus_table("defense/pong-interceptor-vs.json"),
    "psro-pong-interceptor-confirm": lambda: study_table("defense/pong-interceptor-confirm.json"),
    "psro-pong-interceptor-confirm-vs": lambda: versus_table(
        "defense/pong-interceptor-confirm-vs.json"
    ),
    "psro-pong-psro-interceptor": lambda: study_table("defense/pong-psro-interceptor.json"),
    "psro-pong-interceptor-long": lambda: study_table("defense/pong-interceptor-long.json"),
    "psro-pong-interceptor-long-vs": lambda: versus_table("defense/pong-interceptor-long-vs.json"),
    "psro-pong-psro-interceptor-vs": lambda: versus_table("defense/pong-psro-interceptor-vs.json"),
    # detection.md
    "detection-pong-audit": lambda: detection_table("detection/pong-detection-audit.json"),
    "detection-pong-ablations": lambda: saved_table("detection/pong-ablations.json"),
    "detection-pong-fresh": lambda: saved_table("detection/pong-fresh-seeds.json"),
    "detection-mpe-audit": lambda: detection_table("detection/mpe-detection-audit.json"),
    "detection-mpe-ablations": lambda: saved_table("detection/mpe-ablations.json"),
    "detection-stealth": lambda: saved_table("detection/pong-stealth.json"),
    "detection-stealth-competence": lambda: saved_table("detection/pong-stealth-competence.json"),
    "detection-stealth-secret": lambda: saved_table("detection/pong-stealth-secret.json"),
    "detection-pong-games-set3": lambda: games_table("detection/pong-heldout-seeds.json"),
    "detection-mpe-games": lambda: games_table("detection/mpe-heldout.json"),
    "detection-pong-set4": lambda: saved_table("detection/pong-heldout-games.json"),
    "detection-pong-games-set4": lambda: games_table("detection/pong-heldout-games.json"),
    "detection-pong-interceptor": lambda: saved_table(
        "detection/pong-heldout-games-interceptor.json"
    ),
    "detection-pong-blame": lambda: saved_table("detection/pong-blame.json"),
    # mujoco-campaign.md
    "campaign-seeds": campaign_progress_table,
    "campaign-paired": lambda: paired_summary_table(
        "mujoco/ysnp-campaign-attacks.json", "guided-gradient-l1"
    ),
    "campaign-defense": lambda: defense_summary_table(
        "mujoco/ysnp-campaign-defense-summary.json", "defense"
    ),
    "campaign-defense-exploitability": lambda: exploitability_table(
        "mujoco/ysnp-campaign-defense.json"
    ),
    # connect-four.md
    "c4-zoo": zoo_connect_four_table,
    "c4-audit-attacks": lambda: report_section("connect_four/audit-report.md", "Attacks"),
    "c4-audit-defense": lambda: report_section("connect_four/audit-report.md", "Defense"),
    "c4-moves": move_shares_table,
    "c4-baseline-vs-guided": lambda: attack_table(
        "connect_four/attacks-baseline-vs-guided.json", wall=False
    ),
    "c4-paired": lambda: paired_summary_table(
        "connect_four/attacks-baseline-vs-guided.json", "guided-gradient-l1"
    ),
    # benchmarks.md
    "speed-pong": lambda: text_excerpt("speed/bench_pong.txt"),
    "speed-mujoco-breakdown": lambda: text_excerpt("mujoco/breakdown.txt", 60),
    "speed-evaluation-pause": evaluation_pause_table,
    "speed-ppo-vs-sb3": lambda: text_excerpt("speed/ppo_vs_sb3-portfolio.txt"),
    "speed-attacks": attack_cost_table,
    "speed-audit": lambda: text_excerpt("portfolio/audit_quick.txt", 200, skip="["),
    # guide/policies.md
    "zoo-table": zoo_table,
    "zoo-victims": zoo_victims_table,
    # experiments/zoo-fidelity.md
    "zoo-retrain-kicker": retrain_kicker_table,
    # guide/specs.md
    "spec-reference": spec_reference,
}


def pages() -> Iterator[Path]:
    """Every Markdown page under docs/."""
    yield from sorted(DOCS.rglob("*.md"))


def render(name: str) -> str:
    """The body of block ``name``, ending in a newline."""
    if name not in BLOCKS:
        raise KeyError(f"unknown generated block {name!r} (docs/gen_tables.py: BLOCKS)")
    return BLOCKS[name]().rstrip() + "\n"


def refresh(text: str) -> tuple[str, list[str]]:
    """``text`` with every generated block rewritten, and the names of those that changed."""
    changed: list[str] = []

    def one(match: re.Match[str]) -> str:
        name = match.group("name")
        body = render(name)
        if body != match.group("body"):
            changed.append(name)
        return f"<!-- gen:{name} -->\n{body}<!-- /gen:{name} -->"

    return BLOCK.sub(one, text), changed


def main(argv: list[str] | None = None) -> int:
    """Rewrite (or with ``--check`` verify) every generated block under docs/."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only report stale blocks")
    args = parser.parse_args(argv)
    stale = []
    for page in pages():
        text = page.read_text()
        new, changed = refresh(text)
        if changed:
            stale += [f"{page.relative_to(ROOT)}: {name}" for name in changed]
            if not args.check:
                page.write_text(new)
    for line in stale:
        print(("stale: " if args.check else "wrote: ") + line)
    return 1 if stale and args.check else 0


if __name__ == "__main__":
    raise SystemExit(main())
