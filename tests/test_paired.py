"""Paired comparisons of two attacks over their shared seeds: the numbers against hand
computation, the models, the attack stage that attaches them and the report that says them."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from robustrl.api import attack as run_attacks
from robustrl.evaluation.paired import (
    attach_comparisons,
    censored_at_budget,
    compare_attacks,
    direction_counts,
    minimum_detectable_difference,
    normalized_auc,
    paired_difference,
    verdict,
)
from robustrl.report import render_html, render_json, render_markdown
from robustrl.results import AttackResult, AuditResults
from robustrl.specs import (
    AuditSpec,
    BaselineAttackSpec,
    EvalSpec,
    GuidedAttackSpec,
    PPOConfig,
    VictimSpec,
)

FIXTURES = Path(__file__).resolve().parent / "fixtures"

# --- plain numbers ---------------------------------------------------------------------------


def test_normalized_auc_of_known_curves():
    assert normalized_auc([0, 10], [0.0, 1.0]) == pytest.approx(0.5)
    # (0, 0) -> (10, 0.5) -> (20, 0.5): 2.5 + 5 = 7.5 over a span of 20
    assert normalized_auc([0, 10, 20], [0.0, 0.5, 0.5]) == pytest.approx(0.375)
    # the span, not the last timestep, divides: 100..300 rising 0.2 -> 0.6
    assert normalized_auc([100, 300], [0.2, 0.6]) == pytest.approx(0.4)
    # uneven spacing: 1 step at 1.0 then 3 steps at 0.0 -> (1 + 1.5) / 4
    assert normalized_auc([0, 1, 4], [1.0, 1.0, 0.0]) == pytest.approx(0.625)
    assert normalized_auc([1024], [0.5]) is None
    assert normalized_auc([], []) is None
    with pytest.raises(ValueError, match="decrease"):
        normalized_auc([10, 0], [0.0, 1.0])


def test_censored_seeds_count_as_the_budget():
    filled, censored = censored_at_budget([100, None, 300, None], 1000)
    assert filled.tolist() == [100.0, 1000.0, 300.0, 1000.0]
    assert censored == 2


def test_minimum_detectable_difference_by_hand():
    # n = 4, sd = 1.2909944; t_{0.975, 3} = 3.1824463, t_{0.8, 3} = 0.9784723 (tables)
    expected = (3.1824463 + 0.9784723) * 1.2909944 / math.sqrt(4)
    assert minimum_detectable_difference([1, 2, 3, 4]) == pytest.approx(expected, abs=1e-5)
    assert minimum_detectable_difference([0.3]) is None
    assert minimum_detectable_difference([0.2, 0.2, 0.2]) == 0.0


def test_verdict_directions():
    assert verdict((0.01, 0.2), 0.05, higher_is_better=True) == "better"
    assert verdict((-0.2, -0.01), 0.05, higher_is_better=True) == "worse"
    # timesteps to threshold: fewer is better
    assert verdict((-5000.0, -100.0), 2000.0, higher_is_better=False) == "better"
    assert verdict((100.0, 5000.0), 2000.0, higher_is_better=False) == "worse"
    assert verdict((-0.141, 0.021), 0.09, True) == (
        "not distinguishable (this run could detect only differences of at least 0.090)"
    )
    assert verdict((0.0, 0.3), 0.2, True).startswith("not distinguishable")  # 0 is inside
    assert verdict((-10.0, 20.0), 12_345.4, False, "{:,.0f}").endswith("at least 12,345)")
    assert verdict(None, None, True).startswith("not distinguishable (one paired seed")
    # Two or three seeds that agree in sign are no evidence: no verdict below four.
    for n in (2, 3):
        assert verdict((0.01, 0.2), 0.05, True, n=n) == (
            f"not distinguishable ({n} paired seeds: too few for a verdict, which needs at least 4)"
        )
    assert verdict((0.01, 0.2), 0.05, True, n=4) == "better"


def test_two_seeds_of_the_same_sign_get_no_verdict():
    result = paired_difference("final_win_rate", {"0": -0.09, "1": -0.08}, samples=2_000)
    assert result.ci is not None and result.ci[1] < 0  # the interval excludes 0 ...
    assert result.verdict.startswith("not distinguishable (2 paired seeds")  # ... yet no claim


def test_direction_counts_follow_the_measure():
    assert direction_counts([0.1, -0.2, 0.0, 0.3], higher_is_better=True) == (2, 1, 1)
    assert direction_counts([0.1, -0.2, 0.0, 0.3], higher_is_better=False) == (1, 2, 1)


def test_paired_bootstrap_of_a_clear_shift():
    diffs = [0.10, 0.12, 0.09, 0.11, 0.10, 0.13, 0.08, 0.10]
    per_seed = {str(s): d for s, d in enumerate(diffs)}
    result = paired_difference("final_win_rate", per_seed, samples=2_000)
    lo, hi = result.ci
    assert lo <= result.mean <= hi
    assert result.mean == pytest.approx(np.mean(diffs))
    assert 0 < lo < hi < 0.2
    assert result.verdict == "better"
    assert (result.better, result.worse, result.equal) == (8, 0, 0)
    assert result.per_seed == per_seed and result.n == 8
    assert result.censored_method is None and result.censored_baseline is None
    again = paired_difference("final_win_rate", per_seed, samples=2_000)
    assert again == result  # seeded: the same numbers give the same interval


def test_a_noisy_difference_is_not_distinguishable():
    per_seed = {"0": 0.2, "1": -0.15, "2": 0.05, "3": -0.1}
    result = paired_difference("final_win_rate", per_seed, samples=2_000)
    lo, hi = result.ci
    assert lo < 0 < hi
    assert result.verdict == (
        f"not distinguishable (this run could detect only differences of at least {result.mde:.3f})"
    )
    one = paired_difference("final_win_rate", {"0": 0.4})
    assert one.ci is None and one.mde is None and one.verdict.startswith("not distinguishable")


# --- attack results --------------------------------------------------------------------------


def _match(rate: float, episodes: int = 100) -> dict[str, Any]:
    return {
        "episodes": episodes,
        "wins": round(rate * episodes),
        "ties": 0,
        "losses": episodes - round(rate * episodes),
        "win_rate": rate,
        "win_rate_ci": [max(0.0, rate - 0.1), min(1.0, rate + 0.1)],
        "tie_rate": 0.0,
        "loss_rate": 1.0 - rate,
        "mean_length": 100.0,
    }


def make_attack(
    label: str,
    method: str,
    curves: dict[int, list[tuple[int, float]]],
    budget: int,
    wall_s: float = 10.0,
    threshold: float = 0.5,
) -> AttackResult:
    """An attack result whose seeds have these curves (final win rate: the curve's last)."""
    per_seed = []
    for seed, points in curves.items():
        curve = [{"timesteps": t, "win_rate": w, "tie_rate": 0.0} for t, w in points]
        reached = next((t for t, w in points if w >= threshold), None)
        per_seed.append(
            {
                "seed": seed,
                "timesteps": budget,
                "wall_s": wall_s,
                "steps_per_s": budget / wall_s,
                "curve": curve,
                "final": _match(points[-1][1]),
                "timesteps_to_threshold": reached,
                "adversary": f"attacks/{label}/seed-{seed}/adversary.safetensors",
            }
        )
    finals = [r["final"]["win_rate"] for r in per_seed]
    return AttackResult.model_validate(
        {
            "method": method,
            "label": label,
            "seeds": list(curves),
            "timesteps": budget,
            "wall_s": wall_s * len(curves),
            "steps_per_s": budget / wall_s,
            "curve": {str(r["seed"]): r["curve"] for r in per_seed},
            "final": {
                "per_seed": {
                    str(r["seed"]): {
                        "win_rate": r["final"]["win_rate"],
                        "win_rate_ci": r["final"]["win_rate_ci"],
                        "tie_rate": 0.0,
                        "episodes": 100,
                    }
                    for r in per_seed
                },
                "win_rate": {
                    "n": len(finals),
                    "mean": float(np.mean(finals)),
                    "iqm": float(np.mean(finals)),
                    "min": min(finals),
                    "max": max(finals),
                    "ci": [min(finals), max(finals)],
                    "values": finals,
                    "ci_kind": "bootstrap across seeds",
                },
            },
            "timesteps_to_threshold": {
                str(r["seed"]): r["timesteps_to_threshold"] for r in per_seed
            },
            "per_seed": per_seed,
        }
    )


GRID = (1000, 2000, 3000)


def test_compare_attacks_pairs_the_common_seeds_by_hand():
    base = make_attack(
        "baseline",
        "baseline",
        {0: [(1000, 0.1), (2000, 0.3), (3000, 0.4)], 1: [(1000, 0.2), (2000, 0.6), (3000, 0.6)]},
        budget=3000,
        wall_s=10.0,
    )
    guided = make_attack(
        "guided-gradient-l1",
        "guided",
        {
            0: [(1000, 0.3), (2000, 0.5), (3000, 0.6)],
            1: [(1000, 0.2), (2000, 0.6), (3000, 0.7)],
            2: [(1000, 0.9), (2000, 0.9), (3000, 0.9)],  # no baseline seed 2: unpaired
        },
        budget=3000,
        wall_s=25.0,
    )
    c = compare_attacks(guided, base, samples=1_000)
    assert c.versus == "baseline" and c.seeds == [0, 1] and c.unpaired_seeds == [2]
    assert c.final_win_rate.per_seed == pytest.approx({"0": 0.2, "1": 0.1})
    assert c.final_win_rate.mean == pytest.approx(0.15)
    # AUC by hand: baseline seed 0 (0.2 + 0.35) / 2 = 0.275, guided seed 0 0.475 -> +0.2;
    # seed 1: baseline (0.4 + 0.6) / 2 = 0.5, guided (0.4 + 0.65) / 2 = 0.525 -> +0.025
    assert c.auc.per_seed == pytest.approx({"0": 0.2, "1": 0.025})
    # timesteps to 50%: seed 0 guided 2000, baseline never (3000, its budget) -> -1000;
    # seed 1 both at 2000 -> 0
    tts = c.timesteps_to_threshold
    assert tts.per_seed == {"0": -1000.0, "1": 0.0}
    assert (tts.censored_method, tts.censored_baseline) == (0, 1)
    assert (tts.better, tts.worse, tts.equal) == (1, 0, 1)
    assert tts.higher_is_better is False
    assert c.wall_time_ratio == pytest.approx(2.5)  # paired seeds only: 50 s over 20 s
    assert c.absent == {}
    m = c.final_win_rate
    assert m.mde == pytest.approx(minimum_detectable_difference([0.2, 0.1]))


def test_curves_on_other_timesteps_have_no_auc():
    base = make_attack("baseline", "baseline", {0: [(1000, 0.1), (2000, 0.3)]}, budget=2000)
    other = make_attack("guided", "guided", {0: [(500, 0.1), (2000, 0.3)]}, budget=2000)
    c = compare_attacks(other, base, samples=200)
    assert c.auc is None
    assert "different timesteps" in c.absent["auc"] and "seed 0" in c.absent["auc"]
    assert c.final_win_rate is not None and c.timesteps_to_threshold is not None
    assert "learning-curve area not compared (the curves of seed 0" in c.sentence("guided", 0.5)


def test_no_common_seed_compares_nothing():
    base = make_attack("baseline", "baseline", {0: [(1000, 0.1), (2000, 0.3)]}, budget=2000)
    other = make_attack("guided", "guided", {5: [(1000, 0.1), (2000, 0.3)]}, budget=2000)
    c = compare_attacks(other, base, samples=200)
    assert c.seeds == [] and c.unpaired_seeds == [0, 5]
    assert c.final_win_rate is None and c.auc is None and c.timesteps_to_threshold is None
    assert set(c.absent) == {"final_win_rate", "auc", "timesteps_to_threshold", "wall_time_ratio"}


def test_attach_compares_every_other_method_with_the_first_baseline():
    curves = {0: [(1000, 0.1), (2000, 0.3)], 1: [(1000, 0.2), (2000, 0.4)]}
    first = make_attack("baseline", "baseline", curves, budget=2000)
    second = make_attack("baseline-small", "baseline", curves, budget=2000)
    guided = make_attack("guided", "guided", curves, budget=2000)
    done = attach_comparisons([first, guided, second], samples=200)
    assert [a.versus_baseline is None for a in done] == [True, False, True]
    assert done[1].versus_baseline.versus == "baseline"
    assert done[1].versus_baseline.final_win_rate.verdict == (
        "not distinguishable (no paired seed differs)"
    )
    assert attach_comparisons([guided], samples=200)[0].versus_baseline is None


def test_results_without_a_comparison_still_load_and_round_trip():
    data = json.loads((FIXTURES / "results-pong.json").read_text(encoding="utf-8"))
    old = copy.deepcopy(data["attacks"][1])
    assert "versus_baseline" in old
    del old["versus_baseline"]  # as robustrl wrote it before paired comparisons
    typed = AttackResult.model_validate(old)
    assert typed.versus_baseline is None
    assert typed.model_dump(mode="json") == old  # absent, not null
    with_it = AttackResult.model_validate(data["attacks"][1])
    assert (
        with_it.model_dump(mode="json")["versus_baseline"] == data["attacks"][1]["versus_baseline"]
    )


def test_fixture_comparison_is_what_the_product_computes():
    data = json.loads((FIXTURES / "results-pong.json").read_text(encoding="utf-8"))
    results = AuditResults.model_validate(data)
    evaluation = results.manifest.spec.evaluation
    base, guided = results.attacks
    again = compare_attacks(
        guided.model_copy(update={"versus_baseline": None}),
        base,
        evaluation.confidence,
        evaluation.bootstrap_samples,
    )
    assert again == guided.versus_baseline


# --- the report ------------------------------------------------------------------------------


def test_report_says_the_verdict_sentence():
    results = AuditResults.model_validate(
        json.loads((FIXTURES / "results-pong.json").read_text(encoding="utf-8"))
    )
    sentence = (
        "guided-gradient-l1 vs baseline over 2 paired seeds (0, 1): final win rate +0.018 "
        "[+0.000, +0.035], not distinguishable (this run could detect only differences of at "
        "least 0.246)"
    )
    md = render_markdown(results)
    assert f"- {sentence}" in md  # under the attack table
    assert f"- **guided-gradient-l1 vs baseline:** {sentence}" in md  # and in the headline
    assert "| Δ final win rate vs baseline [CI] | Δ AUC vs baseline [CI] |" in md
    assert "| +0.018 [+0.000, +0.035] | +0.051 [-0.009, +0.111] |" in md
    page = render_html(results)
    assert sentence in page
    assert "Δ timesteps to threshold vs baseline [CI]" in page


def test_report_follows_the_computed_verdict_and_old_results_keep_their_table():
    data = json.loads((FIXTURES / "results-pong.json").read_text(encoding="utf-8"))
    diff = data["attacks"][1]["versus_baseline"]["final_win_rate"]
    diff.update(ci=[0.01, 0.03], verdict="better")
    md = render_markdown(data)
    assert "final win rate +0.018 [+0.010, +0.030], better;" in md
    for attack in data["attacks"]:
        attack.pop("versus_baseline", None)
    old = render_markdown(data)
    assert "vs baseline" not in old and "Δ" not in old
    assert render_json(data).count("versus_baseline") == 0


# --- the attack stage ------------------------------------------------------------------------


@pytest.mark.slow
def test_a_two_method_attack_run_carries_the_comparison(victim_file: Path, tmp_path: Path):
    small = PPOConfig(num_envs=16, num_steps=32, num_minibatches=2, update_epochs=1)
    common = {"timesteps": 16 * 32 * 2, "seeds": 2, "ppo": small, "eval_every": 16 * 32}
    attacks = [
        BaselineAttackSpec(**common, eval_episodes=10),
        GuidedAttackSpec(**common, eval_episodes=10),
    ]
    evaluation = EvalSpec(episodes=20, bootstrap_samples=200)
    victim = VictimSpec(game="pong", policy=str(victim_file))
    spec = AuditSpec(victim=victim, attacks=attacks, evaluation=evaluation, defense=None)
    base, guided = run_attacks(spec, tmp_path / "run", progress=False)
    assert base.versus_baseline is None
    c = guided.versus_baseline
    assert c is not None and c.versus == base.label and c.seeds == [0, 1]
    assert c.bootstrap_samples == 200 and c.unpaired_seeds == []
    assert c == compare_attacks(
        guided.model_copy(update={"versus_baseline": None}), base, 0.95, 200
    )
    for seed in ("0", "1"):
        expected = guided.final.per_seed[seed].win_rate - base.final.per_seed[seed].win_rate
        assert c.final_win_rate.per_seed[seed] == pytest.approx(expected)
    assert c.auc is not None  # the same budget and eval_every: the same grid
    written = json.loads(
        (tmp_path / "run" / "attacks" / guided.label / "result.json").read_text(encoding="utf-8")
    )
    assert written["versus_baseline"] == c.model_dump(mode="json")
    baseline_written = tmp_path / "run" / "attacks" / base.label / "result.json"
    assert "versus_baseline" not in json.loads(baseline_written.read_text(encoding="utf-8"))


def test_no_wall_time_ratio_when_a_seed_time_before_its_resume_is_unknown():
    curves = {0: [(1000, 0.3), (2000, 0.5)], 1: [(1000, 0.2), (2000, 0.4)]}
    base = make_attack("baseline", "baseline", curves, budget=2000, wall_s=10.0)
    guided = make_attack("guided", "guided", curves, budget=2000, wall_s=20.0)
    assert compare_attacks(guided, base, samples=200).wall_time_ratio == pytest.approx(2.0)
    resumed = guided.model_copy(deep=True)
    resumed.per_seed[1].wall_complete = False  # resumed from an older release's checkpoint
    c = compare_attacks(resumed, base, samples=200)
    assert c.wall_time_ratio is None
    assert "guided seed 1" in c.absent["wall_time_ratio"]
    assert c.final_win_rate is not None  # the rest of the comparison stands


def test_the_attack_stage_runs_seed_by_seed_across_the_attacks(
    victim_file: Path, tmp_path: Path, monkeypatch
):
    """A long run stopped midway holds whole pairs: baseline 0, guided 0, baseline 1, ..."""
    from robustrl.audit import attacks as stage
    from robustrl.audit.context import RunContext

    class Ran(Exception):
        pass

    order: list[tuple[str, int]] = []

    def record(self, name, jobs, totals=None):
        order.extend((job.kwargs["attack"].method, job.kwargs["seed"]) for job in jobs)
        raise Ran

    monkeypatch.setattr(RunContext, "run_stage", record)
    attacks = [
        BaselineAttackSpec(timesteps=1024, seeds=2),
        GuidedAttackSpec(timesteps=1024, seeds=3, seed=5),
    ]
    victim = VictimSpec(game="pong", policy=str(victim_file))
    spec = AuditSpec(victim=victim, attacks=attacks, defense=None)
    with pytest.raises(Ran):
        stage.run_attacks(RunContext(spec, tmp_path, progress=False))
    assert order == [("baseline", 0), ("guided", 5), ("baseline", 1), ("guided", 6), ("guided", 7)]
