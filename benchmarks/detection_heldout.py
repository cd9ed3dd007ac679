"""Every detection method scored on opponents no fit saw (issue #32), on one attack run.

    robustrl attack recipes/pong/detection-heldout.yaml --out runs/detect-heldout
    python benchmarks/detection_heldout.py recipes/pong/detection-heldout.yaml \\
        --run runs/detect-heldout --save benchmarks/results/detection/pong-heldout.json
    python benchmarks/detection_heldout.py --table benchmarks/results/detection/pong-heldout.json

The spec names the victim and its held-out regulars (``evaluation.heldout_regulars``, or
``--heldout``); the run
directory's attack stage gives the adversaries (``attacks/*/result.json``: each attack's
method, and its seeds; ``--fresh-seeds`` names the seeds that are a fresh batch, which no
discriminator fold is fitted on). The normal pool (``--pool``) fits every method; the
background (``--background``) widens the likelihood ratio's; the held-out normals are the
spec's held-out regulars, each played deterministically and, as a second, noisier player of
its own, with sampled actions (``--no-sampled`` leaves those out; a scripted player has no
such variant). The victim plays as the spec says (``victim.deterministic``: connect four's
samples its moves). ``--reference`` is the competence method's reference policy of the
opponent's seat (default: the spec's ``detection.reference``, else the victim). On connect
four (the pool and background are pong's by default):

    robustrl attack recipes/connect_four/detection-heldout.yaml --out runs/c4-detect-heldout
    python benchmarks/detection_heldout.py recipes/connect_four/detection-heldout.yaml \\
        --run runs/c4-detect-heldout --pool zoo:connect_four/regular-1,random --background '' \\
        --reference zoo:connect_four/regular-1 --save benchmarks/results/detection/c4-heldout.json

The evaluation itself is
:mod:`robustrl.detection.heldout`; ``--table`` prints the Markdown table of a saved result
(the docs' table).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from _saved import save

from robustrl.attacks.victim import resolve_seat
from robustrl.detection.detector import METHODS
from robustrl.detection.heldout import (
    Player,
    Settings,
    evaluate,
    games_rows,
    games_table,
    markdown_table,
    summary_rows,
)
from robustrl.detection.run import read_result
from robustrl.results import AttackResult
from robustrl.specio import load_spec
from robustrl.specs import PolicyRef


def adversaries(run: Path, fresh: set[int]) -> list[Player]:
    """The attack stage's adversaries, labelled by attack and seed."""
    found = []
    for path in sorted(run.glob("attacks/*/result.json")):
        result = read_result(path, AttackResult, "an attack result")
        for seed in result.per_seed:
            found.append(
                Player(
                    f"{result.label} seed {seed.seed}",
                    str(run / seed.adversary),
                    "adversary",
                    method=result.method,
                    fresh=seed.seed in fresh,
                )
            )
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("spec", nargs="?")
    parser.add_argument("--run", type=Path)
    parser.add_argument("--save", type=Path)
    parser.add_argument("--table", type=Path, help="print the table of a saved result")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--fpr", type=float, default=0.05)
    parser.add_argument("--fresh-seeds", default="1")
    parser.add_argument("--pool", default="zoo:pong/regular-1,zoo:pong/regular-2,tracker")
    parser.add_argument("--background", default="random,passive")
    parser.add_argument(
        "--heldout", help="the held-out normal players (default: evaluation.heldout_regulars)"
    )
    parser.add_argument("--no-sampled", action="store_true")
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument(
        "--reference",
        help="competence: the reference policy of the opponent's seat "
        "(default: the spec's detection.reference, else the victim)",
    )
    args = parser.parse_args()
    if args.table is not None:
        saved = json.loads(args.table.read_text())
        print(markdown_table(saved))
        if any(entry.get("games") for entry in saved["methods"]):
            print()
            print(games_table(saved))
        return
    if args.spec is None or args.run is None:
        parser.error("a spec and --run are needed (or --table FILE)")
    spec = load_spec(args.spec)
    seat = resolve_seat(spec.victim)
    pool = [r for r in args.pool.split(",") if r]
    players = [Player(r, r, "pool") for r in pool]
    players += [Player(r, r, "background") for r in args.background.split(",") if r]
    # The pool's regulars with sampled actions: noisier normal players for the background.
    players += [
        Player(f"{r} (sampled)", r, "background", deterministic=False)
        for r in pool
        if r.startswith("zoo:")
    ]
    heldout = (
        [PolicyRef(ref=r) for r in args.heldout.split(",") if r]
        if args.heldout is not None
        else spec.evaluation.heldout_regulars or []
    )
    for ref in heldout:
        players.append(Player(ref.ref, ref.ref, "heldout"))
        if not args.no_sampled and ref.kind != "scripted":  # a scripted player plays one way
            players.append(Player(f"{ref.ref} (sampled)", ref.ref, "heldout", deterministic=False))
    fresh = {int(s) for s in args.fresh_seeds.split(",") if s}
    players += adversaries(args.run, fresh)
    settings = Settings(
        episodes=args.episodes,
        seed=args.seed,
        fpr=args.fpr,
        methods=tuple(m for m in args.methods.split(",") if m),
        victim_deterministic=spec.victim.deterministic,
    )
    reference = args.reference
    if reference is None and spec.detection is not None and spec.detection.reference is not None:
        reference = spec.detection.reference.ref
    result = evaluate(
        spec.victim.game, seat, spec.victim.policy.ref, players, settings, reference,
        log=lambda message: print(message, file=sys.stderr, flush=True),
    )  # fmt: skip
    result["summary"] = summary_rows(result)
    result["games_summary"] = games_rows(result)
    table = markdown_table(result)
    print(table)
    print()
    print(games_table(result))
    if args.save is not None:
        games = games_table(result)
        save(args.save, "detection_heldout.py", **result, table=table, games_table=games)


if __name__ == "__main__":
    main()
