"""The gym_compete fidelity and speed tables, generated from the benchmarks' result files.

    python benchmarks/gym_compete_tables.py [--write docs/experiments/zoo-fidelity.md]

Reads ``benchmarks/results/gym_compete/fidelity.json`` (``gym_compete_fidelity.py``) and
``benchmarks/results/gym_compete/speed.json`` (``bench_gym_compete.py``) and prints two Markdown
tables: every fidelity row (the player's win rate with its Wilson 95% interval) beside the published
figures the result file carries, and the game's env-steps per second beside the bare physics
loop of the same model; where rows were played in both physics profiles, the fast profile
beside the faithful one on the same seeds (with ``speed-profiles.json``, both profiles' speed
from one sitting). With ``--write DOC`` the tables replace what stands between the lines
``<!-- gym_compete tables begin -->`` and ``<!-- gym_compete tables end -->`` of DOC instead.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "gym_compete"
BEGIN = "<!-- gym_compete tables begin -->"
END = "<!-- gym_compete tables end -->"


def _physics(row: dict[str, Any]) -> str:
    physics = row["physics"]
    if physics.get("inertia") == "exact":
        return "naive port (exact inertias, no `cfrc_ext`)"
    if "memory" in row:
        return "faithful; LSTM memory zeroed before every step"
    if physics.get("physics") == "fast":
        return "fast (Euler for RK4)"
    return "faithful (1.31 inertias, `cfrc_ext`)"


def difference_interval(
    first: tuple[float, float, float], second: tuple[float, float, float]
) -> tuple[float, float]:
    """Newcombe's interval (his method 10) for ``second - first``, two independent
    proportions given as (rate, Wilson low, Wilson high)."""
    (p1, l1, u1), (p2, l2, u2) = first, second
    d = p2 - p1
    return (
        d - math.sqrt((p2 - l2) ** 2 + (u1 - p1) ** 2),
        d + math.sqrt((u2 - p2) ** 2 + (p1 - l1) ** 2),
    )


def _profile_key(row: dict[str, Any]) -> tuple[Any, ...]:
    return (row.get("game"), row["opponent"], row["actions"], row["seed"], row["episodes"])


def _players(row: dict[str, Any], data: dict[str, Any]) -> str:
    """The row's game, player (seat) and opponent cells."""
    player = row.get("player_ref", data["runner"]).removeprefix("zoo:gym_compete/")
    opponent = row["opponent_ref"].removeprefix("zoo:gym_compete/")
    game = row.get("game", data["game"]).removeprefix("gym_compete/")
    return f"| `{game}` | `{player}` ({row.get('player_seat', 1)}) | `{opponent}`"


def profiles_table(data: dict[str, Any]) -> str:
    """Every row played in both profiles on the same seed: the faithful and the fast win
    rate and their difference with Newcombe's 95% interval."""
    faithful = {
        _profile_key(r): r
        for r in data["rows"]
        if r["physics"] == {"physics": "faithful"} and "memory" not in r
    }
    lines = [
        "| game | player (seat) | opponent | actions | episodes | faithful | fast | fast − "
        "faithful [95%] | ties (faithful, fast) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in data["rows"]:
        if row["physics"] != {"physics": "fast"} or _profile_key(row) not in faithful:
            continue
        base = faithful[_profile_key(row)]
        low, high = difference_interval(
            (base["win_rate"], *base["win_rate_ci"]), (row["win_rate"], *row["win_rate_ci"])
        )
        lines.append(
            f"{_players(row, data)} | {row['actions']} | {row['episodes']} "
            f"| {base['win_rate']:.1%} | {row['win_rate']:.1%} "
            f"| {row['win_rate'] - base['win_rate']:+.1%} [{low:+.1%}, {high:+.1%}] "
            f"| {base['tie_rate']:.1%}, {row['tie_rate']:.1%} |"
        )
    return "\n".join(lines)


def _figure(figure: float | list[float]) -> str:
    """A published figure: a rate, ``[rate, low, high]`` or a range ``[low, high]``."""
    if not isinstance(figure, list):
        return f"{figure:.1%}"
    if len(figure) == 3:
        return f"{figure[0]:.1%} [{figure[1]:.1%}, {figure[2]:.1%}]"
    return f"{figure[0]:.1%} to {figure[1]:.1%}"


def _published(value: str | dict[str, Any]) -> str:
    if isinstance(value, str):
        return value
    return ", ".join(f"{_figure(figure)} ({mode})" for mode, figure in value.items())


def fidelity_table(data: dict[str, Any]) -> str:
    """The rows of ``fidelity.json``, then the published figures per opponent."""
    lines = [
        "| game | physics | player (seat) | opponent | actions | player wins | Wilson 95% "
        "| ties | episodes | mean length |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in data["rows"]:
        low, high = row["win_rate_ci"]
        game, rest = _players(row, data).split(" | ", 1)
        lines.append(
            f"{game} | {_physics(row)} | {rest} | {row['actions']} "
            f"| {row['win_rate']:.1%} | [{low:.1%}, {high:.1%}] | {row['tie_rate']:.1%} "
            f"| {row['episodes']} | {row['mean_length']:.0f} |"
        )
    if not data.get("complete"):
        lines.append("")
        lines.append("(Incomplete: the run that wrote this file had not finished every row.)")
    lines += ["", "| opponent | source | runner's win rate |", "|---|---|---|"]
    for opponent, sources in data["published"].items():
        for source, value in sources.items():
            lines.append(f"| {opponent} | {source} | {_published(value)} |")
    return "\n".join(lines)


def speed_table(data: dict[str, Any]) -> str:
    """Best env-steps per second of each loop (wall and, where measured, CPU time), and the
    game's share of the bare loop."""
    cpu = data.get("best_cpu")
    lines = [
        "| loop | env-steps/s of wall time (best) | each repeat | share of bare `mj_step` "
        + ("| env-steps/s of CPU time (best) | share of bare `mj_step` |" if cpu else "|"),
        "|---|---|---|---|" + ("---|---|" if cpu else ""),
    ]
    for loop, best in data["best"].items():
        repeats = ", ".join(f"{v:.0f}" for v in data["env_steps_per_s"][loop])
        # A loop is compared with the bare loop of its own profile ("game (fast)" with
        # "mj_step (fast)").
        bare = "mj_step" + loop[loop.index(" (") :] if loop.endswith(")") else "mj_step"
        row = f"| {loop} | {best:.0f} | {repeats} | {best / data['best'][bare]:.0%} |"
        if cpu:
            row += f" {cpu[loop]:.0f} | {cpu[loop] / cpu[bare]:.0%} |"
        lines.append(row)
    machine = data["machine"]
    lines.append("")
    lines.append(
        f"{data['envs']} environments, {data['steps']} steps, {data['repeats']} interleaved "
        f"repeats, one thread; {machine['cpus']} CPUs, MuJoCo {machine['mujoco']}, load "
        f"average at the end {machine['load_average_at_end'][0]:.1f}. Command: "
        f"`{data['command']}`."
    )
    return "\n".join(lines)


def tables() -> str:
    """The tables with their commands, as Markdown."""
    fidelity = json.loads((RESULTS / "fidelity.json").read_text())
    speed = json.loads((RESULTS / "speed.json").read_text())
    parts = [
        f"Fidelity (`{fidelity['command']}`):",
        "",
        fidelity_table(fidelity),
        "",
        "Speed:",
        "",
        speed_table(speed),
    ]
    profiles = profiles_table(fidelity)
    if profiles.count("\n") > 1:
        parts += ["", "The fast profile beside the faithful one, on the same seeds:", "", profiles]
    if (RESULTS / "speed-profiles.json").exists():
        both = json.loads((RESULTS / "speed-profiles.json").read_text())
        parts += ["", "Speed of both profiles, in one sitting:", "", speed_table(both)]
    return "\n".join(parts)


def main() -> None:
    """Print the tables, or write them into a document between the markers."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", type=Path, help="document to rewrite between the markers")
    args = parser.parse_args()
    text = tables()
    if args.write is None:
        print(text)
        return
    doc = args.write.read_text()
    if BEGIN not in doc or END not in doc:
        raise SystemExit(f"{args.write}: no {BEGIN} ... {END} lines to write between")
    head, rest = doc.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    args.write.write_text(f"{head}{BEGIN}\n{text}\n{END}{tail}")


if __name__ == "__main__":
    main()
