"""Every final victim of finished defense runs against named opponents (#33).

    python benchmarks/final_victims_vs.py recipes/connect_four/defense-psro-minimax.yaml \\
        psro=runs/c4-defense-psro-minimax control=runs/c4-defense-control-minimax \\
        regular1=runs/c4-defense-control-regular1 \\
        --opponent minimax-1 --opponent minimax-2 --opponent minimax-3 --games 200 \\
        --save benchmarks/results/defense/c4-minimax-vs-search.json

For the spec's original victim and each ``LABEL=RUN``'s final victims (its
``defense/result.json``, first mix, one per defense seed), the victim's win rate against each
``--opponent`` over ``--games`` games on the same episode seeds, the victim playing as the
spec says (sampling or not); then each label's mean over its defense seeds. Generalization in
the defense stage pools the held-out players; this names them one by one.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from _saved import save

from robustrl.evaluation.matches import evaluation_game, play_match
from robustrl.policies.io import load_policy
from robustrl.specio import load_spec


def win_rates(
    spec: Any, victim: str, opponents: list[str], games: int, seed: int
) -> dict[str, float]:
    """``victim``'s win rate against each opponent."""
    seat = spec.victim.seat if spec.victim.seat is not None else 0
    out = {}
    for name in opponents:
        game = evaluation_game(spec.victim.game, games, seed)
        try:
            me = load_policy(victim, game, seat, seed=seed + 1).actor
            them = load_policy(name, game, 1 - seat, seed=seed + 2).actor
            result = play_match(
                game, seat, me, them, games, seed, deterministic=spec.victim.deterministic
            )
        finally:
            game.close()
        out[name] = result.win_rate
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("spec", type=Path, help="the spec the runs share (its victim)")
    parser.add_argument("runs", nargs="+", help="LABEL=RUN_DIRECTORY")
    parser.add_argument("--opponent", action="append", required=True)
    parser.add_argument("--games", type=int, default=200)
    parser.add_argument("--seed", type=int, default=1_000_000)
    parser.add_argument("--save", type=Path)
    args = parser.parse_args()
    spec = load_spec(args.spec, trust=True)
    victims: list[tuple[str, str, str]] = [("original", "-", spec.victim.policy.ref)]
    for label, _, run in (r.partition("=") for r in args.runs):
        summary = json.loads((Path(run) / "defense" / "result.json").read_text())
        for seed, path in sorted(summary["mixes"][0]["victims"].items()):
            victims.append((label, seed, str(Path(run) / path)))
    rows = []
    for label, seed, ref in victims:
        rates = win_rates(spec, ref, args.opponent, args.games, args.seed)
        rows.append({"label": label, "seed": seed, "victim": ref, "win_rate": rates})
        print(label, seed, "  ".join(f"{k} {v:.3f}" for k, v in rates.items()), flush=True)
    means = {
        label: {
            name: float(np.mean([r["win_rate"][name] for r in rows if r["label"] == label]))
            for name in args.opponent
        }
        for label in dict.fromkeys(r["label"] for r in rows)
    }
    for label, rates in means.items():
        print(f"mean {label}:", "  ".join(f"{k} {v:.3f}" for k, v in rates.items()))
    if args.save:
        save(
            args.save,
            "final_victims_vs.py",
            games=args.games,
            seed=args.seed,
            opponents=args.opponent,
            rows=rows,
            means=means,
        )


if __name__ == "__main__":
    main()
