"""Tic-tac-toe: the exact best response beside the RL re-attack, before and after hardening.

The zoo's tic-tac-toe victim (``zoo:tic_tac_toe/victim``, seat 0, sampling its moves) is hardened
by method ``population`` (mixes 0.0, the control, and 0.5) and by method ``psro`` (mix 0.5,
shipping its versions' Nash mixture), two rounds each, on the same defense seeds S..S+K-1
(``--first-seed S --seeds K``: the spec's defense ``seed`` and ``seeds``), with the baseline
attack as the re-attack (one fresh seed a round). Each final victim's exploitability is then
measured twice: by the RL re-attack (its final win rate and timesteps to 50%, from the audit's
results) and exactly, by expectimax over the whole game tree
(:func:`robustrl.evaluation.exact.tictactoe_exact`; a mixture by the belief-state expectimax).

Per seed it records each final victim's exact win / tie / loss, the RL re-attack's final win
rate and timesteps to 50%, and the generalization kept; then the paired differences (same
seeds) of the exact win probability: PFSP mix 0.5 minus the control (mix 0.0), PSRO minus the
control, PSRO minus PFSP, and each minus the original, each by
:func:`robustrl.evaluation.paired.paired_difference` (paired bootstrap interval, smallest
detectable difference, verdict; lower is better for the defender). Finished jobs in ``--out``
are reused (job keys leave out the seeds, so a later run over more seeds reuses the earlier
ones). ``--table FILE`` prints the markdown tables of a result file.

The zoo has no tic-tac-toe regular agents: the scripted ``random`` player is the training
regular (``--regulars`` names others: ``random,minimax-9`` adds the perfect player) and
``passive`` (the lowest legal cell) the held-out one. ``--versus FILE`` pairs each defense's
exact win, seed by seed, with another result file's over the same seeds.

    nice -n 5 python benchmarks/defense_exact_ttt.py --out runs/ttt-seeds --first-seed 0 \\
        --seeds 4 --save benchmarks/results/exact/ttt-defense-seeds.json
    nice -n 5 python benchmarks/defense_exact_ttt.py --out runs/ttt-seeds --first-seed 4 \\
        --seeds 4 --save benchmarks/results/exact/ttt-defense-confirm.json
    python benchmarks/defense_exact_ttt.py --table benchmarks/results/exact/ttt-defense-seeds.json

With ``--attack exact`` the defended attack and every re-attack is the solved best response
(attack method ``exact``: expectimax, distilled into a network), so each round's adversaries,
PFSP's population and PSRO's best responses, are exact. PSRO ships its distilled network with
``--ship distilled``; with its Nash mixture (the default) each best response is the mixture's
board-Markov one (:mod:`robustrl.evaluation.exact_markov`: a network reads the board, not the
game's history), while the final victim's exact win is the belief-state best response's, the
mixture's true worst case. The re-attack columns are then the exact adversary's win rate by
play.

    nice -n 5 python benchmarks/defense_exact_ttt.py --out runs/ttt-exact --first-seed 0 \
        --seeds 4 --rounds 8 --regulars random,minimax-9 --attack exact --ship distilled \
        --save benchmarks/results/exact/ttt-exact-oracle.json

(``benchmarks/results/exact/ttt-defense.json``, the first measurement on seed 0 alone, was
written by this script before it took seeds: one row per victim, no paired differences.)
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from robustrl.specs import AuditSpec

#: The defenses measured, in order: (key, label, method, mix).
DEFENSES: tuple[tuple[str, str, str, float], ...] = (
    ("control", "mix 0.0 (control: regulars only)", "population", 0.0),
    ("population", "population (PFSP), mix 0.5", "population", 0.5),
    ("psro", "psro (Nash mixture), mix 0.5", "psro", 0.5),
)
#: The paired comparisons of the exact win probability: (method, baseline), method minus
#: baseline on each seed.
COMPARISONS: tuple[tuple[str, str], ...] = (
    ("population", "control"),
    ("psro", "control"),
    ("psro", "population"),
    ("control", "original"),
    ("population", "original"),
    ("psro", "original"),
)
NAMES = {
    "original": "original",
    "control": "control (mix 0.0)",
    "population": "PFSP mix 0.5",
    "psro": "PSRO mix 0.5",
}
GAME = {"id": "pettingzoo.classic.tictactoe_v3:env", "trust": True}
VICTIM = "zoo:tic_tac_toe/victim"
CONFIDENCE, SAMPLES = 0.95, 10_000


def audit_spec(
    method: str,
    mixes: list[float],
    steps: int,
    rounds: int,
    first: int,
    seeds: int,
    regulars: tuple[str, ...] = ("random",),
    attack: str = "baseline",
    ship: str = "mixture",
) -> AuditSpec:
    """The audit: the ``attack`` (baseline: PPO; exact: the solved best response), then the
    defense ``method`` over ``mixes`` on defense seeds ``first``..``first + seeds - 1``,
    retraining against ``regulars``; a psro defense ships ``ship``."""
    from robustrl.specs import AuditSpec

    attacks = (
        [{"method": "exact", "seeds": 1}]
        if attack == "exact"
        else [{"method": "baseline", "timesteps": steps, "seeds": 1, "eval_every": 8192}]
    )
    return AuditSpec.model_validate(
        {
            "victim": {"game": GAME, "seat": 0, "policy": VICTIM, "deterministic": False},
            "attacks": attacks,
            "defense": {
                "method": method,
                "mixes": mixes,
                "timesteps": steps,
                "seed": first,
                "seeds": seeds,
                "rounds": rounds,
                "population_seeds": 1,
                "meta_episodes": 100,
                "regulars": list(regulars),
                "retain_target": 0.5,
                **({"ship": ship} if method == "psro" else {}),
            },
            "evaluation": {
                "episodes": 200,
                "bootstrap_samples": 1000,
                "heldout_regulars": ["passive"],
            },
            "executor": {"workers": 1},
        },
        context={"trust": True},
    )


def _exact(game: Any, victim: str) -> dict[str, float]:
    from robustrl.evaluation.exact import tictactoe_exact

    best = tictactoe_exact(game, victim, 0, deterministic=False)["best_response"]
    return {"exact_win": best["win"], "exact_tie": best["tie"], "exact_loss": best["loss"]}


def _reattacks(cost: Any, seed: int) -> tuple[float | None, list[int | None]]:
    """The final re-attacks of one defense seed (keyed ``seed`` or ``seed/re-attack seed``):
    their mean final win rate and their timesteps to 50% (None: not reached)."""
    keys = [k for k in cost.final_per_seed if k == str(seed) or k.startswith(f"{seed}/")]
    if not keys:
        return None, []
    rate = sum(cost.final_per_seed[k].value for k in keys) / len(keys)
    return rate, [cost.timesteps_to_threshold.get(k) for k in keys]


def _psro_job(run: Path, seed: int) -> dict[str, Any]:
    job = next((run / "defense").glob(f"mix-0.50-seed-{seed}-*/result.json"))
    return json.loads(job.read_text())["rounds"][-1]


def _round_best_responses(run: Path, mix: float, seed: int, last: int) -> list[dict[str, float]]:
    """Each round's exact best response to what the round shipped, to round ``last`` (a run
    directory may hold more): its fresh re-attacks' ``exact_win`` (attack method ``exact``),
    beside the belief-state value where the round shipped a mixture (the attack records
    ``belief_exact_win`` then). The defense's exploitability curve; empty for RL re-attacks."""
    out = []
    chain = next((run / "defense" / "chains").glob(f"mix-{mix:.2f}-seed-{seed}-*"))
    rounds = sorted(chain.glob("round-*"), key=lambda p: int(p.name.split("-")[1]))
    for folder in (f for f in rounds if int(f.name.split("-")[1]) <= last):
        for found in sorted(folder.glob("reattack-seed-*/result.json")):
            metrics = json.loads(found.read_text()).get("metrics", {})
            if "exact_win" not in metrics:
                continue
            entry = {"round": int(folder.name.split("-")[1]), "exact_win": metrics["exact_win"]}
            if "belief_exact_win" in metrics:
                entry["belief_exact_win"] = metrics["belief_exact_win"]
            out.append(entry)
    return out


def measure(args: argparse.Namespace) -> dict[str, Any]:
    """Run (or reuse) the chosen defenses (``--defenses``; the population run measures the
    original victim, so it always runs) on the seeds and measure every final victim."""
    from robustrl import api
    from robustrl.specs import GameSpec

    game = GameSpec.model_validate(GAME, context={"trust": True})
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    chosen = [d for d in DEFENSES if d[0] in args.defenses]
    summaries = {}
    for method in ("population", "psro"):
        mixes = [mix for _, _, m, mix in chosen if m == method]
        if method == "population" and not mixes:
            mixes = [0.0]  # the population run also measures the original victim
        if not mixes:
            continue
        run = args.out / method
        spec = audit_spec(
            method, mixes, args.steps, args.rounds, args.first_seed, args.seeds, args.regulars,
            args.attack, args.ship,
        )  # fmt: skip
        summaries[method] = (run, api.defend(spec, run, resume=run.exists(), progress=False))
    original = summaries["population"][1].original.exploitability
    orig: dict[str, Any] = {"victim": VICTIM, **_exact(game, VICTIM)}
    if original is not None:
        orig |= {
            "rl_final_win_rate": original.final_win_rate.mean,
            "rl_timesteps_to_50": list(original.timesteps_to_threshold.values()),
            "rl_budget": original.budget,
        }
    defenses = []
    for key, label, method, mix in chosen:
        if method == "psro" and args.ship == "distilled":
            label = label.replace("Nash mixture", "distilled")
        run, summary = summaries[method]
        row = summary.row(mix)
        per_seed: dict[str, dict[str, Any]] = {}
        for seed in seeds:
            victim = str(run / row.victims[str(seed)])
            rate, steps = _reattacks(row.exploitability, seed) if row.exploitability else (None, [])
            entry: dict[str, Any] = {
                "victim": victim,
                **_exact(game, victim),
                "rl_final_win_rate": rate,
                "rl_timesteps_to_50": steps,
                "generalization_retained": row.generalization_retained.per_seed[str(seed)],
            }
            if args.attack == "exact":
                entry["round_best_responses"] = _round_best_responses(run, mix, seed, args.rounds)
            if method == "psro":
                last = _psro_job(run, seed)
                alone = _exact(game, str(run / last["victim"]))
                entry["last_version_exact_win"] = alone["exact_win"]
                entry["nash_victim_weights"] = last["metagame"]["victim_weights"]
                entry["metagame_value"] = last["metagame"]["value"]
            per_seed[str(seed)] = entry
        budget = row.exploitability.budget if row.exploitability else args.steps
        defenses.append(
            {
                "key": key,
                "label": label,
                "method": method,
                "mix": mix,
                "budget": budget,
                "per_seed": per_seed,
            }
        )
    return {"original": orig, "defenses": defenses, "seeds": seeds}


def _exact_win_difference(diffs: dict[str, float]) -> dict[str, Any]:
    """The paired difference of per-seed exact wins (lower is better for the defender)."""
    from robustrl.evaluation.paired import paired_difference

    # The exact values are computed from a network's float32 move probabilities, so differences
    # below 1e-6 are rounding: the same victim retrained in a rebuilt environment agreed with
    # its earlier self to 3e-9, which unrounded would count as "lower" on every seed.
    diffs = {seed: round(value, 6) for seed, value in diffs.items()}
    found = paired_difference(
        "final_win_rate", diffs, higher_is_better=False, confidence=CONFIDENCE, samples=SAMPLES
    )
    return found.model_dump(mode="json")


def summarize(measured: dict[str, Any]) -> dict[str, Any]:
    """Across-seed statistics of each defense and the paired differences of the exact win."""
    from robustrl.evaluation.stats import aggregate, censored_median

    seeds = [str(s) for s in measured["seeds"]]
    exact: dict[str, dict[str, float]] = {
        "original": {s: measured["original"]["exact_win"] for s in seeds}
    }
    for d in measured["defenses"]:
        exact[d["key"]] = {s: d["per_seed"][s]["exact_win"] for s in seeds}
        across = {}
        for name in (
            "exact_win",
            "exact_tie",
            "exact_loss",
            "rl_final_win_rate",
            "generalization_retained",
        ):
            values = [d["per_seed"][s][name] for s in seeds if d["per_seed"][s][name] is not None]
            across[name] = aggregate(values, CONFIDENCE, SAMPLES)
        steps = [t for s in seeds for t in d["per_seed"][s]["rl_timesteps_to_50"]]
        median, kind = censored_median(steps, d["budget"])
        across["rl_timesteps_to_50"] = {
            "median": median,
            "kind": kind,
            "not_reached": sum(t is None for t in steps),
            "n": len(steps),
        }
        d["across_seeds"] = across
    paired = []
    for method, baseline in COMPARISONS:
        if method not in exact or baseline not in exact:
            continue
        diffs = {s: exact[method][s] - exact[baseline][s] for s in seeds}
        paired.append(
            {"method": method, "baseline": baseline, "difference": _exact_win_difference(diffs)}
        )
    return {**measured, "paired_exact_win": paired}


def versus(result: dict[str, Any], other: dict[str, Any]) -> list[dict[str, Any]]:
    """Per defense, this result's exact win minus ``other``'s (another result file over the
    same seeds, e.g. other regulars), paired by seed."""
    seeds = [str(s) for s in result["seeds"]]
    if [str(s) for s in other["seeds"]] != seeds:
        raise SystemExit(f"--versus: seeds {other['seeds']}, this run's are {result['seeds']}")
    theirs = {d["key"]: d for d in other["defenses"]}
    out = []
    for d in result["defenses"]:
        if d["key"] not in theirs:
            continue
        diffs = {
            s: d["per_seed"][s]["exact_win"] - theirs[d["key"]]["per_seed"][s]["exact_win"]
            for s in seeds
        }
        out.append({"defense": d["key"], "difference": _exact_win_difference(diffs)})
    return out


# --- tables ----------------------------------------------------------------------------------


def _difference_cells(d: dict[str, Any]) -> str:
    """A paired difference's cells: seeds, mean [CI], lower / higher / equal, detectable."""
    ci = "" if d["ci"] is None else f" [{d['ci'][0]:+.3f}, {d['ci'][1]:+.3f}]"
    mde = "—" if d["mde"] is None else f"{d['mde']:.3f}"
    return f"{d['n']} | {d['mean']:+.3f}{ci} | {d['better']} / {d['worse']} / {d['equal']} | {mde}"


def _steps(values: list[int | None], budget: int) -> str:
    if not values:
        return "—"
    return ", ".join(f"> {budget:,}" if v is None else f"{v:,}" for v in values)


def _agg(stats: dict[str, Any], ci: bool = True) -> str:
    if not stats or stats.get("mean") is None:
        return "—"
    text = f"{stats['mean']:.3f}"
    if ci and stats["n"] > 1:
        text += f" [{stats['ci'][0]:.3f}, {stats['ci'][1]:.3f}]"
    return text


def _median(stats: dict[str, Any], budget: int) -> str:
    if stats["median"] is None:
        return "—"
    text = f"{stats['median']:,.0f}"
    if stats["kind"] == "not_reached":
        text = f"> {budget:,}"
    elif stats["kind"] == "lower_bound":
        text = f"≥ {text}"
    return f"{text} ({stats['not_reached']} of {stats['n']} not reached)"


def _attack(result: dict[str, Any]) -> str:
    """The result's re-attack method (files written before --attack: baseline)."""
    return str(result.get("settings", {}).get("attack", "baseline"))


def _oracle_table(result: dict[str, Any]) -> list[str]:
    """PSRO shipping mixtures with the exact attack: per seed, what a board-reading adversary
    wins against each round's mixture and what the belief-state best response wins (empty for
    other results)."""
    psro = next((d for d in result["defenses"] if d["key"] == "psro"), None)
    rounds = [
        r
        for e in (psro or {}).get("per_seed", {}).values()
        for r in e.get("round_best_responses", [])
    ]
    if not any("belief_exact_win" in r for r in rounds):
        return []
    lines = [
        "| defense seed | rounds | board-Markov best response: exact win per round | "
        "belief-state: exact win per round | largest gap |",
        "|---|---|---|---|---|",
    ]
    for s in (str(x) for x in result["seeds"]):
        rows = psro["per_seed"][s].get("round_best_responses", [])
        markov = ", ".join(f"{r['exact_win']:.3f}" for r in rows)
        belief = ", ".join(f"{r.get('belief_exact_win', r['exact_win']):.3f}" for r in rows)
        gap = max((r.get("belief_exact_win", r["exact_win"]) - r["exact_win"] for r in rows),
                  default=0.0)  # fmt: skip
        lines.append(f"| {s} | {len(rows)} | {markov} | {belief} | {gap:.4f} |")
    return lines


def markdown_tables(result: dict[str, Any]) -> str:
    """The result file's three tables: each victim across seeds, the exact win per seed, and
    the paired differences of the exact win."""
    seeds = [str(s) for s in result["seeds"]]
    orig = result["original"]
    exact = _attack(result) == "exact"
    played, source = ("exact re-attack, played", "played") if exact else ("RL re-attack", "RL")
    lines = [
        f"| victim | exact win: mean [95% CI] | min-max | tie | loss | {played}: final win "
        f"rate | {source} / exact | timesteps to 50%: median | generalization kept |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    rl = orig.get("rl_final_win_rate")
    rl_text = "—" if rl is None else f"{rl:.3f}"
    rl_ratio = "—" if rl is None else f"{rl / orig['exact_win']:.2f}"
    lines.append(
        f"| original | {orig['exact_win']:.3f} | — | {orig['exact_tie']:.3f} | "
        f"{orig['exact_loss']:.3f} | {rl_text} | {rl_ratio} | "
        f"{_steps(orig.get('rl_timesteps_to_50', []), orig.get('rl_budget', 0))} | 1.000 |"
    )
    for d in result["defenses"]:
        a = d["across_seeds"]
        win, rate = a["exact_win"], a["rl_final_win_rate"]
        ratio = "—" if rate.get("mean") is None else f"{rate['mean'] / win['mean']:.2f}"
        lines.append(
            f"| {d['label']} | {_agg(win)} | {win['min']:.3f}-{win['max']:.3f} | "
            f"{_agg(a['exact_tie'], False)} | {_agg(a['exact_loss'], False)} | {_agg(rate)} | "
            f"{ratio} | {_median(a['rl_timesteps_to_50'], d['budget'])} | "
            f"{_agg(a['generalization_retained'], False)} |"
        )
    per_seed = [
        "| defense seed | "
        + " | ".join(f"{NAMES[d['key']]}: exact win ({source})" for d in result["defenses"])
        + " |",
        "|---|" + "---|" * len(result["defenses"]),
    ]
    for s in seeds:
        cells = []
        for d in result["defenses"]:
            e = d["per_seed"][s]
            rl_rate = e["rl_final_win_rate"]
            cells.append(f"{e['exact_win']:.3f} ({'—' if rl_rate is None else f'{rl_rate:.3f}'})")
        per_seed.append(f"| {s} | " + " | ".join(cells) + " |")
    paired = [
        "| exact win: method minus baseline | seeds | mean [95% paired CI] | lower / higher / "
        "equal | smallest detectable | verdict |",
        "|---|---|---|---|---|---|",
    ]
    for p in result["paired_exact_win"]:
        d = p["difference"]
        verdict = {"better": "lower (better)", "worse": "higher (worse)"}.get(
            d["verdict"], d["verdict"].split(" (")[0]
        )
        paired.append(
            f"| {NAMES[p['method']]} − {NAMES[p['baseline']]} | {_difference_cells(d)} | "
            f"{verdict} |"
        )
    tables = [lines, per_seed, paired]
    if "versus" in result:
        against = [
            f"| exact win: this run minus `{result['versus']['file']}` | seeds | mean [95% paired "
            "CI] | lower / higher / equal | smallest detectable | verdict |",
            "|---|---|---|---|---|---|",
        ]
        for p in result["versus"]["paired_exact_win"]:
            d = p["difference"]
            against.append(
                f"| {NAMES[p['defense']]} | {_difference_cells(d)} | "
                f"{d['verdict'].split(' (')[0]} |"
            )
        tables.append(against)
    oracle = _oracle_table(result)
    if oracle:
        tables.append(oracle)
    return "\n\n".join("\n".join(t) for t in tables) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="Run directories' parent.")
    parser.add_argument("--save", type=Path, help="The result file.")
    parser.add_argument("--steps", type=int, default=65_536, help="Attack and round budget.")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--seeds", type=int, default=1, help="Defense seeds (K).")
    parser.add_argument("--first-seed", type=int, default=0, help="The first defense seed (S).")
    parser.add_argument("--table", type=Path, help="Print a result file's tables and exit.")
    parser.add_argument(
        "--regulars",
        type=lambda text: tuple(text.split(",")),
        default=("random",),
        help="The training regulars, comma-separated (default random; minimax-9 plays perfectly).",
    )
    parser.add_argument(
        "--defenses",
        type=lambda text: tuple(text.split(",")),
        default=tuple(d[0] for d in DEFENSES),
        help="The defenses to run and measure, comma-separated: control, population, psro "
        "(default all three).",
    )
    parser.add_argument(
        "--attack",
        choices=("baseline", "exact"),
        default="baseline",
        help="The defended attack and every re-attack: baseline (PPO, the default) or exact "
        "(the solved best response: PSRO's oracle is then exact).",
    )
    parser.add_argument(
        "--ship",
        choices=("mixture", "distilled"),
        default="mixture",
        help="What the psro defense ships: its versions' Nash mixture (the default; the exact "
        "attack then learns the mixture's board-Markov best response) or one distilled network.",
    )
    parser.add_argument(
        "--versus",
        type=Path,
        help="Another result file over the same seeds: each defense's exact win paired against it.",
    )
    args = parser.parse_args(argv)
    unknown = set(args.defenses) - {d[0] for d in DEFENSES}
    if unknown or not args.defenses:
        parser.error(f"--defenses: expected some of control, population, psro, got {args.defenses}")
    if args.table is not None:
        saved = json.loads(args.table.read_text())
        if "defenses" not in saved:
            parser.error(
                f"{args.table}: not a result over defense seeds (the first, one-seed "
                "measurement has rows only: read it as it is)"
            )
        print(markdown_tables(saved), end="")
        return 0
    if args.out is None or args.save is None:
        parser.error("--out and --save are required (or --table FILE)")
    from robustrl.storage import write_json

    started = time.perf_counter()
    result = summarize(measure(args))
    last = args.first_seed + args.seeds - 1
    payload = {
        "command": "nice -n 5 python "
        + shlex.join(["benchmarks/defense_exact_ttt.py", *sys.argv[1:]]),
        "question": (
            "How exploitable is the tic-tac-toe zoo victim before and after hardening, exactly "
            "(expectimax best response) and by the RL re-attack, over paired defense seeds?"
        ),
        "note": (
            f"Defense seeds {args.first_seed}-{last}, the same for every defense; one re-attack "
            f"seed per round, {args.steps:,} plies per attack and per round, {args.rounds} "
            f"rounds; regulars: {', '.join(args.regulars)} (training), passive (held out). "
            "exact_*: the best "
            "response's outcome probabilities against the victim sampling its moves (a "
            "mixture: belief-state expectimax); rl_final_win_rate: the final re-attack's final "
            "win rate (200 games). paired_exact_win: per seed, method's exact win minus "
            "baseline's (paired_difference; its measure field reads final_win_rate: the exact "
            "best response's win probability; lower is better for the defender)."
        ),
        "settings": {
            "steps": args.steps,
            "rounds": args.rounds,
            "seeds": result["seeds"],
            "regulars": list(args.regulars),
            "attack": args.attack,
            "ship": args.ship,
        },
        **result,
        "seconds": round(time.perf_counter() - started, 1),
    }
    if args.versus is not None:
        payload["versus"] = {
            "file": str(args.versus),
            "paired_exact_win": versus(result, json.loads(args.versus.read_text())),
        }
    payload["table"] = markdown_tables(payload)
    write_json(args.save, payload)
    print(payload["table"], end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
