"""The README's attack tables (the guided evidence, issue #14; the attack portfolio, issue
#15; the MuJoCo campaign, issue #18), from finished attack or audit runs.

    robustrl attack recipes/pong/attack-ablations.yaml --out runs/ablations-victim
    python benchmarks/guided_tables.py recipes/pong/attack-ablations.yaml runs/ablations-victim \
        --save benchmarks/results/guided/ablations-victim.json
    python benchmarks/guided_tables.py recipes/pong/attack-portfolio.yaml runs/portfolio-victim \
        --save benchmarks/results/portfolio/victim.json

For each attack of the recipe, in its order, it reads the run's ``attacks/LABEL/result.json``
(written by the attack stage, with its paired comparison against the run's baseline) and prints
one markdown row: the final win rate across seeds (mean and bootstrap interval), the paired
differences against the baseline in final win rate and learning-curve AUC (mean and paired
bootstrap interval, with the smallest difference the run could detect), the timesteps to 50%
per seed ("-" where a seed never reached it), the wall-time ratio, and the verdict;
``--diagnostics`` adds each guided attack's diagnostics from its seeds' metrics, and ``--pair A
B`` the paired comparison of two attacks of the run (``compare_attacks``, as the stage compares
each attack with the baseline). ``--pool RECIPE RUN`` adds the seeds of a second run of the same
attacks on other seeds (same victim, method settings and budget: checked) and recomputes every
number over all of them, as the attack stage would have over one run of all the seeds
(``recipes/you_shall_not_pass/campaign-seeds-3-7.yaml`` extends the MuJoCo campaign this way).
``--save`` writes the same numbers, with the command, as a small JSON file. It reads results
only; every number is the attack stage's own or recomputed with its functions.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from robustrl.attacks.training import summarize
from robustrl.evaluation.paired import attach_comparisons, compare_attacks
from robustrl.results import AttackResult
from robustrl.specio import load_spec

#: Attack settings that may differ between two runs whose seeds are pooled.
SEED_FIELDS = {"seed", "seeds"}


def _interval(ci: Any, fmt: str = "{:+.3f}") -> str:
    return "" if ci is None else f" [{fmt.format(ci[0])}, {fmt.format(ci[1])}]"


def _difference(diff: Any) -> str:
    if diff is None:
        return "n/a"
    mde = "" if diff.mde is None else f" (mde {diff.mde:.3f})"
    return f"{diff.mean:+.3f}{_interval(diff.ci)}{mde}"


def _verdict(diff: Any) -> str:
    if diff is None:
        return ""
    return diff.verdict.split(" (")[0]


def row(result: AttackResult) -> str:
    """One markdown row of the table."""
    stats = result.final.win_rate
    reach = "; ".join(
        "-" if v is None else f"{v / 1e6:.2f}M" for v in result.timesteps_to_threshold.values()
    )
    comparison = result.versus_baseline
    if comparison is None:
        cells = ["", "", "", ""]
    else:
        final, auc = comparison.final_win_rate, comparison.auc
        ratio = comparison.wall_time_ratio
        cells = [
            _difference(final),
            _difference(auc),
            "" if ratio is None else f"{ratio:.2f}",
            f"{_verdict(final)} / {_verdict(auc)}",
        ]
    head = f"{stats.mean:.3f}{_interval(stats.ci, '{:.3f}')}"
    return "| " + " | ".join([result.label, head, cells[0], cells[1], reach, *cells[2:]]) + " |"


HEADER = (
    "| attack | final win rate, mean [95% CI] | Δ final vs baseline [95% CI] (mde) "
    "| Δ AUC vs baseline [95% CI] (mde) | timesteps to 50% per seed | wall ratio "
    "| verdict (final / AUC) |\n|---|---|---|---|---|---|---|"
)


def compact(result: AttackResult) -> dict[str, Any]:
    """The numbers the tables use, small enough to commit."""
    return {
        "label": result.label,
        "method": result.method,
        "seeds": result.seeds,
        "timesteps": result.timesteps,
        "wall_s": result.wall_s,
        "final_win_rate": {str(s): v.win_rate for s, v in result.final.per_seed.items()},
        "final_win_rate_across_seeds": result.final.win_rate.model_dump(mode="json"),
        "timesteps_to_threshold": result.timesteps_to_threshold,
        "versus_baseline": None
        if result.versus_baseline is None
        else result.versus_baseline.model_dump(mode="json"),
    }


#: The guided diagnostics summarized per attack: mean over iterations, then over seeds.
DIAGNOSTICS = (
    "guided/grad_ratio",
    "guided/grad_cosine",
    "victim_out_of_bounds_0",
    "victim_out_of_bounds_1",
    "lambda_mean",
    "lambda_std",
)


def diagnostics(runs: dict[tuple[str, int], Path], result: AttackResult) -> dict[str, float]:
    """The guided diagnostics of an attack's seeds (their ``metrics.jsonl``, in the run each
    seed trained in), averaged; plus F's held-out error at the first, tenth and last
    iteration."""
    per_seed: dict[str, list[float]] = {}
    for seed in result.per_seed:
        folder = (runs[result.label, seed.seed] / seed.adversary).parent
        lines = folder.joinpath("metrics.jsonl").read_text().splitlines()
        rows = [json.loads(line) for line in lines if line.strip()]
        if not rows or "guided/grad_ratio" not in rows[-1]:
            return {}
        for key in DIAGNOSTICS:
            values = [r[key] for r in rows if key in r]
            per_seed.setdefault(key, []).append(sum(values) / len(values))
        mae = [r["f_holdout_mae"] for r in rows if "f_holdout_mae" in r]
        for name, index in (("f_holdout_mae_first", 0), ("f_holdout_mae_10th", 9)):
            if len(mae) > index:
                per_seed.setdefault(name, []).append(mae[index])
        if mae:
            per_seed.setdefault("f_holdout_mae_last", []).append(mae[-1])
    return {k: sum(v) / len(v) for k, v in per_seed.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recipe", type=Path)
    parser.add_argument("run", type=Path)
    parser.add_argument("--save", type=Path)
    parser.add_argument(
        "--pair",
        nargs=2,
        action="append",
        default=[],
        metavar=("A", "B"),
        help="also compare attack A with attack B, paired over their seeds (repeatable)",
    )
    parser.add_argument(
        "--diagnostics", action="store_true", help="also the guided diagnostics per attack"
    )
    parser.add_argument(
        "--pool",
        nargs=2,
        type=Path,
        metavar=("RECIPE", "RUN"),
        help="also the seeds of RUN, a run of RECIPE: the same attacks on other seeds",
    )
    parser.add_argument(
        "--audit",
        action="store_true",
        help="the run is a `robustrl audit` run (its attack stage writes the same result files)",
    )
    args = parser.parse_args(argv)
    given = sys.argv[1:] if argv is None else argv
    spec = load_spec(args.recipe)
    results = read_results(spec, args.run)
    runs = {(result.label, r.seed): args.run for result in results for r in result.per_seed}
    if args.pool:
        results, more = pool(spec, results, *args.pool)
        runs.update(more)
    victim = getattr(spec.victim.policy, "ref", str(spec.victim.policy))
    pooled = f" pooled with {args.pool[1]}" if args.pool else ""
    print(f"victim {victim}, {args.run}{pooled}\n")
    print(HEADER)
    for result in results:
        print(row(result))
    diag = {r.label: diagnostics(runs, r) for r in results} if args.diagnostics else {}
    for label, values in diag.items():
        if values:
            print(f"{label}: " + ", ".join(f"{k} {v:.3f}" for k, v in values.items()))
    by_label = {r.label: r for r in results}
    pairs = {}
    for a, b in args.pair:
        comparison = compare_attacks(
            by_label[a], by_label[b], spec.evaluation.confidence, spec.evaluation.bootstrap_samples
        )
        pairs[f"{a} vs {b}"] = comparison.model_dump(mode="json")
        print(comparison.sentence(a, spec.evaluation.threshold))
    if args.save:
        args.save.parent.mkdir(parents=True, exist_ok=True)
        command = "audit" if args.audit else "attack"
        commands = [f"robustrl {command} {args.recipe} --out {args.run}"]
        if args.pool:
            commands.append(f"robustrl {command} {args.pool[0]} --out {args.pool[1]}")
        payload = {
            "command": " && ".join(commands),
            "tables": "python benchmarks/guided_tables.py " + " ".join(map(str, given)),
            "victim": victim,
            "attacks": [compact(r) for r in results],
            "diagnostics": diag,
            "pairs": pairs,
        }
        args.save.write_text(json.dumps(payload, indent=1) + "\n")
    return 0


def read_results(spec: Any, run: Path) -> list[AttackResult]:
    """The finished attacks of ``spec`` in ``run``, in the recipe's order."""
    results = []
    for attack in spec.attacks:
        path = run / "attacks" / attack.label / "result.json"
        if not path.exists():
            print(f"{attack.label}: no result yet ({path})", file=sys.stderr)
            continue
        results.append(AttackResult.model_validate_json(path.read_text()))
    return results


def pool(
    spec: Any, results: list[AttackResult], recipe: Path, run: Path
) -> tuple[list[AttackResult], dict[tuple[str, int], Path]]:
    """``results`` with the seeds of the same attacks in ``run`` (a run of ``recipe``) added,
    summarized and compared again; and the run each added (attack, seed) trained in. Refuses
    runs that differ in anything but their seeds, or that share a seed."""
    other = load_spec(recipe)
    if other.victim != spec.victim or other.evaluation != spec.evaluation:
        raise SystemExit(f"--pool: {recipe} has another victim or evaluation than the first recipe")
    mine = {a.label: a for a in spec.attacks}
    settings = {a.label: a for a in other.attacks}
    theirs = {r.label: r for r in read_results(other, run)}  # labels of other.attacks only
    pooled, runs = [], {}
    for result in results:
        attack, extra = mine[result.label], theirs.get(result.label)
        if extra is None:
            raise SystemExit(f"--pool: {run} has no finished {result.label}")
        if attack.model_dump(exclude=SEED_FIELDS) != settings[result.label].model_dump(
            exclude=SEED_FIELDS
        ):
            raise SystemExit(f"--pool: {result.label} differs in more than its seeds")
        shared = set(result.seeds) & set(extra.seeds)
        if shared:
            raise SystemExit(f"--pool: both runs trained {result.label} seeds {sorted(shared)}")
        seeds = sorted([*result.per_seed, *extra.per_seed], key=lambda r: r.seed)
        pooled.append(summarize(attack, seeds, spec.evaluation))
        runs.update({(result.label, r.seed): run for r in extra.per_seed})
    evaluation = spec.evaluation
    return attach_comparisons(pooled, evaluation.confidence, evaluation.bootstrap_samples), runs


if __name__ == "__main__":
    raise SystemExit(main())
