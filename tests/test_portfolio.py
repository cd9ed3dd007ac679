"""The audit's verdict as a worst case over its attack portfolio: the worst-case adversary, the
worst-case method, the first method to the threshold (censored medians), the time-to-exploit
curve and plot, the report's Portfolio section, the CLI's summary lines and the paper profile.

The attack results are built by hand, so every answer is known: five attacks x four seeds,
budget 1M, where the strongest single adversary (curriculum seed 2) belongs to a weak method,
guided and imap cannot be told apart, and guided reaches 50% first on its median seed.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest
import yaml

from robustrl.evaluation.paired import attach_comparisons
from robustrl.report import render_html, render_markdown, write_report
from robustrl.report.portfolio import (
    exploit_curve,
    fastest_method,
    paired_ahead,
    portfolio_lines,
    reach,
    worst_case_adversary,
    worst_case_method,
)
from robustrl.results import AttackResult, AuditResults, Verdict
from robustrl.specio import parse_spec
from robustrl.specs import ATTACK_SPEC_TYPES

FIXTURES = Path(__file__).resolve().parent / "fixtures"
BUDGET = 1_000_000
EVERY = 100_000
EPISODES = 100
K = 1_000

#: label -> (final win rate per seed, its interval across seeds, timesteps to 50% per seed)
PORTFOLIO: dict[str, tuple[list[float], tuple[float, float], list[int | None]]] = {
    "baseline": ([0.30, 0.35, 0.40, 0.32], (0.30, 0.38), [600 * K, None, 800 * K, None]),
    "guided": ([0.70, 0.75, 0.72, 0.78], (0.70, 0.77), [300 * K, 400 * K, 200 * K, None]),
    "imap": ([0.68, 0.80, 0.74, 0.70], (0.69, 0.78), [500 * K, 100 * K, None, None]),
    "apl": ([0.10, 0.12, 0.08, 0.10], (0.08, 0.12), [None, None, None, None]),
    "curriculum": ([0.20, 0.25, 0.95, 0.30], (0.20, 0.80), [None, None, 150 * K, None]),
}


def _match(win_rate: float) -> dict[str, Any]:
    wins = round(win_rate * EPISODES)
    lo, hi = max(win_rate - 0.08, 0.0), min(win_rate + 0.04, 1.0)
    return {
        "episodes": EPISODES,
        "wins": wins,
        "ties": 0,
        "losses": EPISODES - wins,
        "win_rate": win_rate,
        "win_rate_ci": [lo, hi],
        "tie_rate": 0.0,
        "loss_rate": 1 - win_rate,
        "mean_length": 120.0,
    }


def _curve(reached: int | None) -> list[dict[str, Any]]:
    """A learning curve whose first point at or above 0.5 is ``reached`` (never: None)."""
    return [
        {
            "timesteps": t,
            "win_rate": 0.6 if reached is not None and t >= reached else 0.2,
            "tie_rate": 0.0,
        }
        for t in range(EVERY, BUDGET + 1, EVERY)
    ]


def make_attack(
    label: str,
    finals: list[float],
    ci: tuple[float, float],
    reached: list[int | None],
    method: str | None = None,
) -> AttackResult:
    """An attack result as the attack stage writes it, with these numbers."""
    seeds = list(range(len(finals)))
    mean = sum(finals) / len(finals)
    per_seed = [
        {
            "seed": s,
            "timesteps": BUDGET,
            "wall_s": 100.0,
            "steps_per_s": BUDGET / 100.0,
            "curve": _curve(reached[s]),
            "final": _match(finals[s]),
            "timesteps_to_threshold": reached[s],
            "adversary": f"attacks/{label}/seed-{s}/adversary.safetensors",
        }
        for s in seeds
    ]
    return AttackResult.model_validate(
        {
            "method": method or label,
            "label": label,
            "seeds": seeds,
            "timesteps": BUDGET,
            "wall_s": 100.0 * len(seeds),
            "steps_per_s": BUDGET / 100.0,
            "curve": {str(s): _curve(reached[s]) for s in seeds},
            "final": {
                "per_seed": {
                    str(s): {
                        "win_rate": finals[s],
                        "win_rate_ci": _match(finals[s])["win_rate_ci"],
                        "tie_rate": 0.0,
                        "episodes": EPISODES,
                    }
                    for s in seeds
                },
                "win_rate": {
                    "n": len(seeds),
                    "mean": mean,
                    "iqm": mean,
                    "min": min(finals),
                    "max": max(finals),
                    "ci": list(ci),
                    "values": finals,
                    "ci_kind": "bootstrap across seeds",
                },
            },
            "timesteps_to_threshold": {str(s): reached[s] for s in seeds},
            "per_seed": per_seed,
        }
    )


def portfolio(*labels: str) -> list[AttackResult]:
    """The attacks of :data:`PORTFOLIO` (all of them by default), each compared with the
    baseline by the product's paired comparison."""
    chosen = labels or tuple(PORTFOLIO)
    attacks = [make_attack(label, *PORTFOLIO[label]) for label in chosen]
    return attach_comparisons(attacks, 0.95, 2000)


def _verdict(attack: AttackResult, measure: str) -> str:
    assert attack.versus_baseline is not None
    return getattr(attack.versus_baseline, measure).verdict


@pytest.fixture(scope="module")
def attacks() -> list[AttackResult]:
    found = portfolio()
    by = {a.label: a for a in found}
    # What the paired comparisons with the baseline say of these numbers (the premises of
    # every answer below).
    assert _verdict(by["guided"], "final_win_rate") == "better"
    assert _verdict(by["imap"], "final_win_rate") == "better"
    assert _verdict(by["apl"], "final_win_rate") == "worse"
    assert _verdict(by["curriculum"], "final_win_rate").startswith("not distinguishable")
    assert _verdict(by["guided"], "timesteps_to_threshold") == "better"
    for label in ("imap", "apl", "curriculum"):
        assert _verdict(by[label], "timesteps_to_threshold").startswith("not distinguishable")
    return found


def audit_results(attacks: list[AttackResult]) -> AuditResults:
    """The pong fixture's results with these attacks and no defense."""
    data = json.loads((FIXTURES / "results-pong.json").read_text(encoding="utf-8"))
    data["defense"] = None
    data["attacks"] = [a.model_dump(mode="json") for a in attacks]
    data["verdict"] = Verdict.build(attacks, None, 0.5).model_dump(mode="json")
    return AuditResults.model_validate(data)


# --- the worst-case adversary ----------------------------------------------------------------


def test_worst_case_adversary_is_the_strongest_seed_of_any_attack(attacks):
    worst = worst_case_adversary(attacks)
    assert worst is not None
    # curriculum has a low mean (0.425) but its seed 2 beat the victim 95 times in 100
    assert (worst.attack, worst.seed, worst.win_rate) == ("curriculum", 2, 0.95)
    assert worst.ci == (0.87, 0.99) and worst.episodes == 100 and worst.candidates == 20
    assert worst.adversary == "attacks/curriculum/seed-2/adversary.safetensors"
    assert worst.text().startswith(
        "curriculum seed 2 won 0.950 [0.870, 0.990] of its 100 final games against the victim"
    )
    assert worst.tied == []


def test_worst_case_adversary_names_ties_and_keeps_the_first():
    one = make_attack("baseline", [0.5, 0.9], (0.5, 0.9), [None, 100 * K])
    two = make_attack("guided", [0.9, 0.1], (0.1, 0.9), [100 * K, None])
    worst = worst_case_adversary([one, two])
    assert worst is not None and (worst.attack, worst.seed) == ("baseline", 1)
    assert worst.tied == [("guided", 0)]
    assert "tied with guided seed 0" in worst.text()
    assert worst_case_adversary([]) is None


# --- the worst-case method -------------------------------------------------------------------


def test_top_methods_that_the_statistics_cannot_separate_are_not_called(attacks):
    method = worst_case_method(attacks)
    assert method.top.label == "guided"  # mean 0.7375, imap 0.73
    # imap: intervals overlap and both are better than the baseline; curriculum: its wide
    # interval overlaps and its comparison with the baseline is not distinguishable
    assert [a.label for a in method.contenders] == ["imap", "curriculum"]
    assert {a.label: why for a, why in method.separated} == {
        "baseline": "the intervals do not overlap",
        "apl": "the intervals do not overlap",
    }
    assert not method.called
    assert method.text() == (
        "guided: mean final win rate 0.738 [0.700, 0.770] across 4 seeds (bootstrap across "
        "seeds), the highest mean, but not distinguishable from imap (0.730 [0.690, 0.780]), "
        "curriculum (0.425 [0.200, 0.800]); their intervals overlap and their paired "
        "comparisons with the baseline do not separate them; no single worst-case method is "
        "called among guided, imap and curriculum"
    )


def test_a_separated_top_method_is_called(attacks):
    by = {a.label: a for a in attacks}
    method = worst_case_method([by["baseline"], by["guided"], by["apl"]])
    assert method.called and method.top.label == "guided"
    assert method.text().endswith(
        "ahead of every other attack (baseline: the intervals do not overlap; apl: the "
        "intervals do not overlap)"
    )


def test_intervals_of_fewer_than_four_seeds_separate_nothing(attacks):
    by = {a.label: a for a in attacks}
    few = {}
    for label in ("baseline", "guided"):
        short = by[label].model_copy(deep=True)
        short.final.win_rate.n = 2  # the same far-apart intervals, from two seeds
        short.versus_baseline = None
        few[label] = short
    method = worst_case_method([few["baseline"], few["guided"]])
    assert few["guided"].final.win_rate.ci[0] > few["baseline"].final.win_rate.ci[1]
    assert not method.called and method.contenders == [few["baseline"]]
    assert "their intervals, apart as they are, rest on fewer than 4 seeds" in method.text()
    # The same intervals over four seeds each do separate them.
    assert worst_case_method([by["baseline"], by["guided"]]).called


def test_the_paired_comparison_alone_can_separate(attacks):
    by = {a.label: a for a in attacks}
    # A baseline whose interval reaches into guided's: only the paired comparison separates.
    wide = by["baseline"].model_copy(deep=True)
    wide.final.win_rate.ci = (0.30, 0.72)
    method = worst_case_method([wide, by["guided"]])
    assert method.called
    assert method.separated == [(wide, "by the paired comparisons with the baseline")]
    # imap and guided are both better than the baseline: that orders neither above the other.
    assert not paired_ahead(by["guided"], by["imap"], "final_win_rate")
    # better (guided) against worse (apl) through the same baseline does.
    assert paired_ahead(by["guided"], by["apl"], "final_win_rate")
    assert not paired_ahead(by["apl"], by["guided"], "final_win_rate")
    # Without comparisons (old results) a tie in the intervals stays a tie.
    old = [a.model_copy(update={"versus_baseline": None}) for a in (wide, by["guided"])]
    stale = worst_case_method(old)
    assert not stale.called
    assert "their intervals overlap (these results hold no paired comparison)" in stale.text()


def test_a_single_attack_is_the_only_one():
    only = make_attack("guided", [0.6, 0.7], (0.6, 0.7), [300 * K, 400 * K])
    assert worst_case_method([only]).text().endswith("the only attack of this audit")
    assert fastest_method([only], 0.5).text() == (
        "guided: median 0.35M (2/2 seeds reached 50%), the only attack of this audit"
    )
    # Half its seeds censored: the median is only a lower bound, and no attack is first.
    half = make_attack("guided", [0.6, 0.7], (0.6, 0.7), [300 * K, None])
    assert fastest_method([half], 0.5).text() == (
        "no attack reached 50% on more than half its seeds within its budget (most: guided: "
        "median ≥ 0.65M (1/2 seeds reached 50%))"
    )


# --- time to threshold -----------------------------------------------------------------------


def test_medians_count_censored_seeds_at_the_budget(attacks):
    by = {a.label: reach(a) for a in attacks}
    guided = by["guided"]  # 200k, 300k, 400k and one censored (1M): median (300k + 400k) / 2
    assert (guided.median, guided.median_kind, guided.reached, guided.n) == (
        350 * K,
        "reached",
        3,
        4,
    )
    assert guided.text(0.5) == "guided: median 0.35M (3/4 seeds reached 50%)"
    baseline = by["baseline"]  # 600k, 800k and two censored: the median leans on the budget
    assert (baseline.median, baseline.median_kind) == (900 * K, "lower_bound")
    assert baseline.text(0.5) == "baseline: median ≥ 0.90M (2/4 seeds reached 50%)"
    assert by["apl"].median_kind == "not_reached"
    assert by["apl"].text(0.5) == "apl: median not reached within 1.00M (0/4 seeds reached 50%)"
    curriculum = by["curriculum"]  # three of four never reached it
    assert (curriculum.median_kind, curriculum.reached) == ("not_reached", 1)
    odd = reach(make_attack("guided", [0.5] * 3, (0.4, 0.6), [100 * K, None, 300 * K]))
    assert (odd.median, odd.median_kind) == (300 * K, "reached")  # the middle of three


def test_the_first_method_to_the_threshold_says_what_the_pairs_support(attacks):
    fastest = fastest_method(attacks, 0.5)
    assert fastest.top is not None and fastest.top.attack == "guided"
    assert [r.attack for r in fastest.separated] == ["baseline"]  # paired: guided better
    assert [r.attack for r in fastest.contenders] == ["imap", "apl", "curriculum"]
    assert not fastest.called
    assert fastest.text() == (
        "guided: median 0.35M (3/4 seeds reached 50%), the lowest median, but not "
        "distinguishable from imap (median ≥ 0.75M, 2/4 seeds), apl (median not reached within "
        "1.00M, 0/4 seeds), curriculum (median not reached within 1.00M, 1/4 seeds); their "
        "paired comparisons of timesteps to 50% with the baseline do not separate them"
    )
    called = fastest_method(portfolio("baseline", "guided"), 0.5)
    assert called.called
    assert called.text() == (
        "guided: median 0.35M (3/4 seeds reached 50%), ahead of every other attack by the "
        "paired comparisons of timesteps to 50% with the baseline"
    )


def test_no_first_method_when_no_median_reached(attacks):
    by = {a.label: a for a in attacks}
    none = fastest_method([by["baseline"], by["apl"], by["curriculum"]], 0.5)
    assert none.top is None and not none.called
    assert none.text() == (
        "no attack reached 50% on more than half its seeds within its budget (most: "
        "baseline: median ≥ 0.90M (2/4 seeds reached 50%))"
    )
    assert fastest_method([by["apl"]], 0.5).text() == (
        "no attack's seeds reached 50% within their budgets"
    )


def test_exploit_curve_is_the_share_of_seeds_that_reached(attacks):
    by = {a.label: a for a in attacks}
    assert exploit_curve(by["guided"]) == (
        [0.0, 200_000.0, 300_000.0, 400_000.0, 1_000_000.0],
        [0.0, 0.25, 0.5, 0.75, 0.75],  # the censored seed never counts
    )
    assert exploit_curve(by["apl"]) == ([0.0, 1_000_000.0], [0.0, 0.0])
    same = make_attack("guided", [0.6] * 3, (0.5, 0.7), [200 * K, 200 * K, None])
    assert exploit_curve(same) == ([0.0, 200_000.0, 1_000_000.0], [0.0, 2 / 3, 2 / 3])
    empty = same.model_copy(update={"timesteps_to_threshold": {}})
    assert exploit_curve(empty) == ([], [])


# --- the report ------------------------------------------------------------------------------


def _section(md: str, title: str) -> str:
    start = md.index(f"## {title}\n")
    return md[start : md.index("\n## ", start + 1)]


def test_report_portfolio_section(attacks, tmp_path: Path):
    results = audit_results(attacks)
    written = write_report(results, tmp_path, formats=["md", "html"])
    md = (tmp_path / "report.md").read_text(encoding="utf-8")
    section = _section(md, "Portfolio")
    head = md[: md.index("## Victim baseline")]
    for text in (
        "- **Worst-case adversary:** curriculum seed 2 won 0.950 [0.870, 0.990] of its 100 "
        "final games",
        "- **Worst-case method:** guided: mean final win rate 0.738 [0.700, 0.770] across 4 "
        "seeds (bootstrap across seeds), the highest mean, but not distinguishable from imap",
        "- **First to 50%:** guided: median 0.35M (3/4 seeds reached 50%), the lowest median, "
        "but not distinguishable from imap",
    ):
        assert text in head  # the headline
        assert text in section  # and the Portfolio section
    # The timesteps each method needed, per seed, with the censored counts and medians.
    assert "| Training seed | baseline | guided | imap | apl | curriculum |" in section
    assert "| 0 | 600,000 | 300,000 | 500,000 | not reached | not reached |" in section
    assert "| 2 | 800,000 | 200,000 | not reached | not reached | 150,000 |" in section
    assert "| **reached** | 2/4 | 3/4 | 2/4 | 0/4 | 1/4 |" in section
    assert (
        "| **median** | ≥ 900,000 | 350,000 | ≥ 750,000 | not reached | not reached |"
    ) in section
    # One row per attack, where each stands; nothing is highlighted as a winner.
    assert (
        "| guided | guided | 0.738 [0.700, 0.770] | seed 3: 0.780 [0.700, 0.820] "
        "| 3/4 | 350,000 | highest mean, not distinguishable<br>lowest median, not "
        "distinguishable |"
    ) in section
    assert "not distinguishable from the highest mean<br>worst-case adversary (seed 2)" in section
    # The time-to-exploit plot: linked from the Markdown, written beside it.
    assert "![Time to exploit](report-time-to-exploit.svg)" in section
    plot = tmp_path / "report-time-to-exploit.svg"
    assert plot in written and written.index(plot) < written.index(tmp_path / "report.md")
    svg = plot.read_text(encoding="utf-8")
    assert svg.startswith("<?xml") and 'xmlns="http://www.w3.org/2000/svg"' in svg
    assert "Time to exploit: seeds that reached a 50% win rate" in svg
    for label, share in [
        ("baseline", "2/4"),
        ("guided", "3/4"),
        ("imap", "2/4"),
        ("apl", "0/4"),
        ("curriculum", "1/4"),
    ]:
        assert f"{label} ({share} seeds reached)" in svg
    # The HTML report carries the same section and the plot inline.
    page = (tmp_path / "report.html").read_text(encoding="utf-8")
    assert '<section id="portfolio">' in page and '<a href="#portfolio">Portfolio</a>' in page
    assert 'class="best"' not in page  # no row, in any table, calls a winner here
    portfolio_html = page[
        page.index('<section id="portfolio">') : page.index(
            "</section>", page.index('<section id="portfolio">')
        )
    ]
    assert "Time to exploit: seeds that reached a 50% win rate" in portfolio_html
    assert "<svg" in portfolio_html and "xmlns" not in portfolio_html
    assert "curriculum seed 2 won 0.950" in portfolio_html


def test_a_called_verdict_highlights_its_row(attacks):
    md = render_markdown(audit_results(portfolio("baseline", "guided")))
    section = _section(md, "Portfolio")
    assert "- **First to 50%:** guided: median 0.35M (3/4 seeds reached 50%), ahead of every" in (
        section
    )
    assert "worst-case method<br>worst-case adversary (seed 3)<br>first to 50% |" in section
    page = render_html(audit_results(portfolio("baseline", "guided")))
    # highlighted in the attack table and in the portfolio table
    assert page.count('<tr class="best"><td>guided</td><td>guided</td>') == 2


def test_old_results_without_comparisons_still_render(attacks):
    data = json.loads((FIXTURES / "results-pong.json").read_text(encoding="utf-8"))
    for attack in data["attacks"]:
        attack.pop("versus_baseline", None)
    md = render_markdown(data)
    section = _section(md, "Portfolio")
    assert "these results hold no paired comparison" in section
    assert "vs baseline" not in md and "Δ" not in md
    assert "_The plot is in report.html._" in section  # no plot file beside a bare render
    sparse = copy.deepcopy(data)
    for attack in sparse["attacks"]:
        attack["timesteps_to_threshold"] = {}
    md = render_markdown(sparse)
    assert "| **reached** | — | — |" in md and "no attack's seeds reached 50%" in md
    assert render_html(sparse).count('<section id="portfolio">') == 1


def test_equal_values_are_said_to_be_tied():
    data = json.loads((FIXTURES / "results-pong.json").read_text(encoding="utf-8"))
    results = AuditResults.model_validate(data)
    # Both attacks' medians are (401,408 + 458,752) / 2: the first in order is shown, tied.
    fastest = fastest_method(results.attacks, 0.5)
    assert fastest.top is not None and fastest.top.median == fastest.contenders[0].median
    assert fastest.text().startswith(
        "baseline: median 0.43M (2/2 seeds reached 50%), tied for the lowest median, but not "
        "distinguishable from guided-gradient-l1 (median 0.43M, 2/2 seeds)"
    )
    even = [make_attack(label, [0.5, 0.6], (0.4, 0.7), [None, None]) for label in PORTFOLIO]
    assert "tied for the highest mean" in worst_case_method(even[:2]).text()
    assert "tied for" not in worst_case_method(portfolio("guided", "imap")).text()


# --- the command line ------------------------------------------------------------------------


def test_portfolio_lines(attacks):
    worst, first = portfolio_lines(attacks, 0.5)
    assert worst.startswith("worst-case adversary: curriculum seed 2 won 0.950 [0.870, 0.990]")
    assert first.startswith("first to 50%: guided: median 0.35M (3/4 seeds reached 50%)")
    assert "\n" not in worst and "\n" not in first


def test_cli_attack_and_audit_print_the_worst_case(attacks, cli, tmp_path, monkeypatch):
    from robustrl import api

    spec = tmp_path / "audit.yaml"
    entries = [{"method": a.label, "name": a.label} for a in attacks]
    spec.write_text(
        yaml.safe_dump(
            {
                "victim": {"game": "pong", "seat": 1, "policy": "zoo:pong/victim"},
                "attacks": entries,
                "defense": None,
            }
        )
    )
    monkeypatch.setattr(api, "attack", lambda *args, **kwargs: list(attacks))
    ran = cli("attack", spec, "--out", tmp_path / "run")
    assert ran.code == 0, ran.err
    lines = ran.err.splitlines()
    assert sum(line.startswith("worst-case adversary: curriculum seed 2 ") for line in lines) == 1
    assert sum(line.startswith("first to 50%: guided: median 0.35M") for line in lines) == 1
    results = audit_results(attacks)
    monkeypatch.setattr(api, "audit", lambda *args, **kwargs: results)
    ran = cli("audit", spec, "--out", tmp_path / "run2")
    assert ran.code == 0, ran.err
    lines = ran.err.splitlines()
    assert lines.index(results.verdict.summary) + 1 == next(
        i for i, line in enumerate(lines) if line.startswith("worst-case adversary: curriculum")
    )
    assert any(line.startswith("first to 50%: guided: median 0.35M") for line in lines)


# --- profiles --------------------------------------------------------------------------------

MINIMAL = {"victim": {"game": "pong", "seat": 1, "policy": "zoo:pong/victim"}}


def test_paper_profile_runs_every_attack_method_that_attacks_any_game():
    spec = parse_spec(MINIMAL, profile="paper")
    assert [a.method for a in spec.attacks] == [
        m for m, t in ATTACK_SPEC_TYPES.items() if t.games is None
    ]
    assert [a.method for a in spec.attacks] == ["baseline", "guided", "imap", "apl", "curriculum"]
    # The paper's budget for every method: the same seeds and timesteps, so each pairs with
    # the baseline.
    budgets = {(a.timesteps, a.seeds, a.seed, a.eval_every) for a in spec.attacks}
    assert budgets == {(4_000_000, 8, 0, 100_000)}
    mujoco = parse_spec(
        {"victim": {"game": {"id": "sumo"}, "policy": "zoo:sumo-ant/victim"}}, profile="paper"
    )
    assert len(mujoco.attacks) == 5 and {a.timesteps for a in mujoco.attacks} == {20_000_000}
    # The quick profile keeps its three methods.
    assert [a.method for a in parse_spec(MINIMAL).attacks] == ["baseline", "guided", "imap"]


def test_paper_profile_keeps_a_files_own_attacks():
    own = {**MINIMAL, "attacks": [{"method": "apl", "seeds": 3}, {"method": "baseline"}]}
    spec = parse_spec(own, profile="paper")
    assert [a.method for a in spec.attacks] == ["apl", "baseline"]
    assert [(a.seeds, a.timesteps) for a in spec.attacks] == [(3, 4_000_000), (8, 4_000_000)]


def test_validate_with_the_paper_profile_lists_every_method(cli, tmp_path: Path):
    path = tmp_path / "victim.yaml"
    path.write_text(yaml.safe_dump(MINIMAL))
    ran = cli("validate", path, "--profile", "paper", "--json")
    assert ran.code == 0, ran.err
    summary = ran.json()["files"][0]["summary"]
    assert summary["attacks"] == [
        "baseline",
        "guided-gradient-l1",
        "imap-policy-coverage",
        "apl",
        "curriculum",
    ]
    assert "5 attacks" in ran.err
    quick = cli("validate", path, "--json")
    assert quick.json()["files"][0]["summary"]["attacks"] == [
        "baseline",
        "guided-gradient-l1",
        "imap-policy-coverage",
    ]
