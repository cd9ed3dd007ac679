"""Same seeds, same bits: the check that a speed change left the algorithm alone.

    PYTHONPATH=/path/to/older/checkout python benchmarks/bitcheck.py reference.json   # writes
    python benchmarks/bitcheck.py reference.json                                      # compares

Trains, in this process with one torch thread, a baseline, a guided, an IMAP (policy coverage)
and an APL adversary (3 PPO iterations each against the shipped pong victim, evaluated every
iteration) and a short self-play agent, and records the sha256 of each saved network, the
learning curves, the final evaluations and the last iteration's training metrics (timings left
out). Given a file that does not exist it writes the record there; given an existing one it
prints ``IDENTICAL`` or ``DIFFERENT`` with what differs, and exits 1 when different. A record
holds for the machine it was made on (MKL picks its kernels by CPU model): make the reference
with the older checkout on the machine that runs the check.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from same_iterations import is_timing


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def record(work: Path) -> dict[str, Any]:
    """Everything the check compares, as JSON-ready data."""
    from robustrl.attacks.training import train_adversary
    from robustrl.rl.selfplay import selfplay
    from robustrl.specs import EvalSpec, GameSpec, GuidedAttackSpec, VictimSpec, parse_attack

    victim = VictimSpec(game="pong", policy="zoo:pong/victim", seat=1)
    out: dict[str, Any] = {}
    for method in ("baseline", "guided", "imap", "apl"):
        settings: dict[str, Any] = {
            "method": method,
            "timesteps": 8192 * 3,
            "eval_every": 8192,
            "eval_episodes": 50,
        }
        if method == "guided" and "term_epochs" in GuidedAttackSpec.model_fields:
            # Algorithm 1's schedule (the term in every epoch), as releases before the field ran.
            settings["term_epochs"] = None
        attack = parse_attack(settings)
        folder = work / method
        result = train_adversary(victim, attack, EvalSpec(episodes=50), 0, folder, progress=False)
        out[method] = {
            "weights": _digest(folder / "adversary.safetensors"),
            "curve": [point.model_dump() for point in result.curve],
            "final": result.final.model_dump(),
            "metrics": {k: v for k, v in result.metrics.items() if not is_timing(k)},
        }
    selfplay(GameSpec(id="pong"), 8192 * 2, 0, work / "selfplay", progress=False)
    out["selfplay"] = _digest(work / "selfplay" / "agent.safetensors")
    return json.loads(json.dumps(out))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("reference", type=Path, help="the record to write, or to compare with")
    args = parser.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory(prefix="robustrl-bitcheck-") as work:
        now = record(Path(work))
    if not args.reference.exists():
        args.reference.write_text(json.dumps(now, indent=1))
        print(f"reference written: {args.reference}")
        return
    then = json.loads(args.reference.read_text())
    # A record from before a method existed does not hold it: compare what both hold.
    missing = sorted(set(now) - set(then))
    if missing:
        print("not in the reference (not compared): " + ", ".join(missing))
    differ = [name for name in sorted(then) if now.get(name) != then.get(name)]
    print("IDENTICAL" if not differ else "DIFFERENT: " + ", ".join(differ))
    sys.exit(1 if differ else 0)


if __name__ == "__main__":
    main()
