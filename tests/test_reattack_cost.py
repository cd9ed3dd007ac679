"""benchmarks/reattack_cost.py: a hardened victim's re-attack cost from attack runs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(root: Path, name: str, budget: int, seeds: dict[int, tuple[int | None, float]]) -> Path:
    """A finished attack run's result and adversary cards, as robustrl writes them."""
    run = root / name
    per_seed = []
    for seed, (reached, final) in seeds.items():
        folder = run / "attacks" / "baseline" / f"seed-{seed}"
        folder.mkdir(parents=True)
        card = {"training": {"victim": {"policy": {"ref": f"{name}/victim.mixture.json"}}}}
        (folder / "adversary.json").write_text(json.dumps(card))
        per_seed.append(
            {
                "seed": seed,
                "adversary": f"attacks/baseline/seed-{seed}/adversary.safetensors",
                "timesteps_to_threshold": reached,
                "final": {"win_rate": final, "win_rate_ci": [final - 0.05, final + 0.05]},
            }
        )
    result = {"timesteps": budget, "per_seed": per_seed}
    (run / "attacks" / "baseline" / "result.json").write_text(json.dumps(result))
    return run


def test_the_median_is_censored_at_the_budget_and_counts_what_reaches_within_3x(
    benchmark, tmp_path
):
    bench = benchmark("reattack_cost")
    runs = [
        _run(tmp_path, "seed-4", 1_500_000, {400: (500_000, 0.7), 401: (None, 0.3)}),
        _run(tmp_path, "seed-5", 1_500_000, {500: (1_300_000, 0.55), 501: (None, 0.2)}),
    ]
    summary, rows = bench.measure(runs, 400_000)
    assert [r["seed"] for r in rows] == [400, 401, 500, 501]
    assert rows[0]["victim"] == "seed-4/victim.mixture.json"
    assert summary["n"] == 4 and summary["reached"] == 2
    assert summary["reached_within_3x_original"] == 1  # 1.3M is above 3 x 400k
    # Two of four never reach 50%: the median lies at the budget or beyond (a lower bound).
    assert summary["median_kind"] == "lower_bound"
    assert summary["median_timesteps"] == 1_400_000 and summary["ratio_to_original"] == 3.5
    assert summary["final_win_rate"]["mean"] == pytest.approx(0.4375)


def test_runs_without_attack_results_are_refused(benchmark, tmp_path):
    with pytest.raises(SystemExit, match="no attacks"):
        benchmark("reattack_cost").measure([tmp_path], 400_000)
