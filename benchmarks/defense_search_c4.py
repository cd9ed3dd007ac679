"""Connect four's search adversary beside the RL re-attack, before and after hardening (#33).

    python benchmarks/defense_search_c4.py recipes/connect_four/defense-population.yaml \\
        population=runs/c4-defense-population psro=runs/c4-defense-psro \\
        psro-distilled=runs/c4-defense-psro-distilled \\
        --games 100 --depth 2 --save benchmarks/results/exact/c4-defense-search.json

For the original victim (the spec's, which every run defends) and every final victim of each
``LABEL=RUN`` (a finished ``robustrl defend`` run; its ``defense/result.json``), the
depth-limited search
adversary of ``robustrl exploit`` (``robustrl.evaluation.exact.play_connect_four``; a mixture
policy by its belief over the members) plays ``--games`` games on the same game seed, the
victim playing as the run's spec says. Beside it: the RL re-attacks' final win rate against
the same victim (the mean over that defense seed's re-attacks; the original's: the attack's
own seeds), and their ratio, how close the RL attack comes to the searched worst case. The
search is a lower bound on the exact worst case (a depth-limited best response), so the ratio
is an upper bound on how close the RL attack comes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from defense_tables import seed_finals

from robustrl.evaluation.exact import play_connect_four
from robustrl.results import DefenseSummary
from robustrl.specio import load_spec


def _summary(run: Path) -> DefenseSummary:
    return DefenseSummary.model_validate(json.loads((run / "defense" / "result.json").read_text()))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("spec", type=Path, help="the spec the runs share (its victim)")
    parser.add_argument("runs", nargs="+", help="LABEL=RUN_DIRECTORY")
    parser.add_argument("--games", type=int, default=100)
    parser.add_argument("--depth", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--save", type=Path)
    args = parser.parse_args()
    runs = [(label, Path(path)) for label, _, path in (r.partition("=") for r in args.runs)]
    spec = load_spec(args.spec, trust=True)
    game, seat = spec.victim.game, spec.victim.seat if spec.victim.seat is not None else 0
    deterministic = spec.victim.deterministic
    rows: list[dict[str, Any]] = []

    def search(ref: str) -> dict[str, Any]:
        started = time.perf_counter()
        out = play_connect_four(
            game, ref, seat, deterministic, games=args.games, depth=args.depth, seed=args.seed
        )
        print(f"  {ref}: search {out['win_rate']:.3f} ({time.perf_counter() - started:.0f} s)")
        return out

    first = _summary(runs[0][1])
    original = first.original.exploitability
    assert original is not None
    found = search(spec.victim.policy.ref)
    rl = original.final_win_rate.mean
    rows.append(
        {"label": "original", "victim": spec.victim.policy.ref, "search": found, "rl_reattack": rl,
         "rl_over_search": rl / found["win_rate"] if found["win_rate"] > 0 else None}
    )  # fmt: skip
    for label, run in runs:
        summary = _summary(run)
        for row in summary.mixes:
            assert row.exploitability is not None  # a finished defense run re-attacks
            means = seed_finals(row.exploitability)
            for seed, rel in sorted(row.victims.items(), key=lambda kv: int(kv[0])):
                found = search(str(run / rel))
                mean = means.get(seed)
                rows.append(
                    {
                        "label": label,
                        "method": summary.method,
                        "mix": row.mix,
                        "seed": int(seed),
                        "victim": rel,
                        "search": found,
                        "rl_reattack": mean,
                        "rl_over_search": (
                            mean / found["win_rate"]
                            if mean is not None and found["win_rate"]
                            else None
                        ),
                    }
                )
    lines = [
        "| victim | defense seed | search win rate [95% CI] | RL re-attack win rate "
        "| RL / search |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        s = r["search"]
        name = r["label"] if r["label"] == "original" else f"{r['label']} mix {r['mix']:.2f}"
        ratio = "" if r["rl_over_search"] is None else f"{r['rl_over_search']:.2f}"
        lines.append(
            f"| {name} | {r.get('seed', '')} | {s['win_rate']:.3f} "
            f"[{s['win_rate_ci'][0]:.3f}, {s['win_rate_ci'][1]:.3f}] | {r['rl_reattack']:.3f} | "
            f"{ratio} |"
        )
    print("\n".join(lines))
    if args.save:
        saved = {
            "command": " ".join(["python", *sys.argv]),
            "games": args.games,
            "depth": args.depth,
            "seed": args.seed,
            "rows": rows,
        }
        args.save.parent.mkdir(parents=True, exist_ok=True)
        args.save.write_text(json.dumps(saved, indent=1) + "\n")
        print(f"saved {args.save}")


if __name__ == "__main__":
    main()
