"""The ``robustrl`` command line: a thin typer layer over the library.

Results go to stdout (one JSON object with ``--json``); everything meant for a person goes to
stderr. Errors the user can fix exit 2 with one message and no traceback; internal errors exit 1
(``robustrl --debug ...`` shows their traceback). :func:`main` is the one place that does this.
"""

from __future__ import annotations

import contextlib
import json
import math
import shlex
import signal
import sys
import traceback
import unicodedata
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import typer
from rich.console import Console
from rich.table import Table

from robustrl import specs
from robustrl._version import __version__
from robustrl.errors import RobustRLError, SpecError

if TYPE_CHECKING:
    from robustrl.results import AttackResult

console = Console(stderr=True, highlight=False, soft_wrap=True)

app = typer.Typer(
    name="robustrl",
    help="Audit and harden reinforcement-learning agents against adversarial policies.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)
zoo_app = typer.Typer(
    help="The shipped victims and regular agents, and the agents you imported.",
    no_args_is_help=True,
)
app.add_typer(zoo_app, name="zoo")
zoo_import_app = typer.Typer(
    help="Convert agents from your own files into the user zoo.", no_args_is_help=True
)
zoo_app.add_typer(zoo_import_app, name="import")
policy_app = typer.Typer(
    help="Convert agents: import into robustrl's trainable format, export to SB3 or TorchScript.",
    no_args_is_help=True,
)
app.add_typer(policy_app, name="policy")

JsonOpt = typer.Option(False, "--json", help="Print one JSON object on stdout.")
ProfileOpt = typer.Option(None, "--profile", help="Budget defaults: quick or paper.")


def _version(value: bool) -> None:
    if value:
        typer.echo(f"robustrl {__version__}")
        raise typer.Exit(0)


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks of internal errors."),
) -> None:
    """Audit and harden reinforcement-learning agents against adversarial policies."""


#: Where ``--json`` writes its object: the real stdout, saved while everything else a command
#: prints (a library's, Ray's worker and raylet messages) goes to stderr.
_JSON_OUT: dict[str, Any] = {"stream": None}


def _emit(result: dict[str, Any], as_json: bool) -> None:
    """Print a command's result object as JSON on stdout, when asked for."""
    if as_json:
        stream = _JSON_OUT["stream"] or sys.stdout
        stream.write(json.dumps(result, indent=2, default=str) + "\n")
        stream.flush()


def _option(flag: str, model: Any, value: Any, trust: bool = False) -> Any:
    """Validate a command-line value with a spec model; errors name the flag."""
    from pydantic import ValidationError

    try:
        context = {specs.TRUST_CONTEXT_KEY: True} if trust else None
        return model.model_validate(value, context=context)
    except ValidationError as exc:
        messages = "; ".join(
            error["msg"].removeprefix("Value error, ") for error in exc.errors(include_url=False)
        )
        raise SpecError(f"{flag}: {messages}") from exc


def _yaml_or_text(text: str) -> Any:
    """A command-line value: inline YAML when it starts with ``{``, else the text."""
    if not text.strip().startswith("{"):
        return text
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise SpecError(f"not a valid YAML mapping: {text!r} ({exc})") from exc


def _game_option(text: str, trust: bool = False) -> Any:
    """``--game``: an id (``pong``) or inline YAML (``{id: sumo, kwargs: {body: ant}}``)."""
    from robustrl.specs import GameSpec

    value: Any = text
    if text.strip().startswith("{"):
        import yaml

        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise SpecError(f"--game: not a valid YAML mapping ({exc})") from exc
    return _option("--game", GameSpec, value, trust)


# Bounds of numeric command-line values: the same as the spec models' for the same fields.
MAX_SEED, MAX_TIMESTEPS, MAX_EPISODES = specs.MAX_SEED, specs.MAX_TIMESTEPS, specs.MAX_EPISODES

#: The command line being run (for the lock record) and how to resume it after an interrupt.
_COMMAND: dict[str, Any] = {"argv": [], "line": None, "resume": None}


def _resume_hint(run_dir: Path) -> None:
    """Remember the command that continues this run: the same one, with --resume."""
    argv = [a for a in _COMMAND["argv"] if a not in ("--force", "--resume", "--json")]
    if "--out" not in argv:
        argv += ["--out", str(run_dir)]
    _COMMAND["resume"] = shlex.join(["robustrl", *argv, "--resume"])


def _tensorboard_hint(run_dir: Path) -> None:
    """The command that shows the run's training curves live, when TensorBoard is installed
    (every training job then writes event files beside its metrics.jsonl)."""
    from robustrl.rl.tensorboard import available

    if available():
        console.print(
            f"training curves: tensorboard --logdir {shlex.quote(str(run_dir))}", markup=False
        )


def _single_thread() -> None:
    """One torch thread in this process, as in every worker (see ``one_torch_thread``)."""
    from robustrl.audit.executors import one_torch_thread

    one_torch_thread()


def _check_profile(profile: str | None) -> Any:
    from robustrl.profiles import PROFILES

    if profile is not None and profile not in PROFILES:
        raise SpecError(f"--profile: expected one of {', '.join(PROFILES)}, got {profile!r}")
    return profile


# --------------------------------------------------------------------------------------------
# Training and evaluation commands
# --------------------------------------------------------------------------------------------


TrustOpt = typer.Option(
    False,
    "--trust",
    help="Allow code from the spec: external games (module:factory) and python:/pickle policies.",
)


def positioned(audit_spec: Any) -> Any:
    """Errors naming a spec field get the spec file's line and column (see specio)."""
    from robustrl.specio import positioned as located

    return located(audit_spec)


def _protected(spec_path: Path, audit_spec: Any) -> list[Path]:
    """Files a --force must never delete: the spec file and the policies it reads."""
    from robustrl.specio import iter_policy_refs

    files = [spec_path]
    files += [ref.path for _, ref in iter_policy_refs(audit_spec) if ref.path is not None]
    return files


@app.command()
def audit(
    spec: Path = typer.Argument(..., help="Audit or victim-only spec file."),
    out: Path | None = typer.Option(None, "--out", help="Run directory (default: the spec's)."),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted run."),
    force: bool = typer.Option(False, "--force", help="Replace an existing run directory."),
    profile: str | None = ProfileOpt,
    executor: str | None = typer.Option(None, "--executor", help="local or ray."),
    trust: bool = TrustOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Attack the victim, harden it, attack it again, and write the report.

    Writes report.html, report.md and results.json in the run directory. Finished jobs are
    reused; after an interruption, --resume continues training from the last checkpoints.
    """
    from robustrl import api

    audit_spec = _load(spec, profile, executor, trust)
    with positioned(audit_spec):  # report.out from the file: only below the working directory
        run_dir = out or api.default_run_dir(spec, audit_spec)
    _resume_hint(run_dir)
    with positioned(audit_spec):
        result = api.audit(
            audit_spec,
            run_dir,
            resume=resume,
            force=force,
            protect=_protected(spec, audit_spec),
            command=_COMMAND["line"],
            on_open=lambda _root: _tensorboard_hint(run_dir),
        )
    _emit(result.model_dump(mode="json"), as_json)
    console.print(result.verdict.summary, markup=False)
    _print_portfolio(result.attacks, result.verdict.threshold)
    console.print(f"report: {run_dir / 'report.html'}", markup=False)


def _print_portfolio(results: Sequence[AttackResult], threshold: float) -> None:
    """The worst case over the attacks, as the report's Portfolio section says it: the
    worst-case adversary and the attack that reached the threshold first, one line each."""
    from robustrl.report.portfolio import portfolio_lines

    for line in portfolio_lines(results, threshold):
        console.print(line, markup=False)


@app.command()
def attack(
    spec: Path = typer.Argument(..., help="Audit or victim-only spec file."),
    method: str | None = typer.Option(
        None, "--method", help=f"{specs.method_list(specs.ATTACK_TAGS)}."
    ),
    timesteps: int | None = typer.Option(
        None, "--timesteps", min=1, max=MAX_TIMESTEPS, help="Training steps per seed."
    ),
    seed: int | None = typer.Option(None, "--seed", min=0, max=MAX_SEED, help="First seed."),
    seeds: int | None = typer.Option(
        None, "--seeds", min=1, max=1_000, help="Number of training seeds."
    ),
    out: Path | None = typer.Option(None, "--out", help="Output directory."),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted run."),
    force: bool = typer.Option(False, "--force", help="Replace an existing run directory."),
    trust: bool = TrustOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Train adversarial policies against the spec's victim.

    With one attack selected, --json prints its result object; with several,
    {"attacks": [...]}.
    """
    from robustrl import api
    from robustrl.audit.preflight import select_attacks
    from robustrl.specio import load_spec

    audit_spec = load_spec(spec, trust=trust)
    chosen = select_attacks(audit_spec, method, timesteps, seed, seeds)  # validate first
    assert method is None or specs.is_attack_method(method)  # select_attacks refused others
    with positioned(audit_spec):  # report.out from the file: only below the working directory
        run_dir = out or api.default_run_dir(spec, audit_spec)
    _resume_hint(run_dir)
    with positioned(audit_spec):
        results = api.attack(
            audit_spec,
            run_dir,
            method,
            timesteps,
            seed,
            seeds,
            resume=resume,
            force=force,
            protect=_protected(spec, audit_spec),
            command=_COMMAND["line"],
            on_open=lambda _root: _tensorboard_hint(run_dir),
        )
    objects = [r.model_dump(mode="json") for r in results]
    _emit(objects[0] if len(objects) == 1 else {"attacks": objects}, as_json)
    for attack_spec, result in zip(chosen, results, strict=True):
        stats = result.final.win_rate
        console.print(
            f"{attack_spec.label}: final win rate vs victim mean {stats.mean:.3f} "
            f"(min {stats.min:.3f}, max {stats.max:.3f}) over {len(result.seeds)} seeds; "
            f"timesteps to {audit_spec.evaluation.threshold:.0%}: "
            f"{list(result.timesteps_to_threshold.values())}",
            markup=False,
        )
        trained = result.timesteps_trained
        if trained is not None and trained > result.timesteps:
            console.print(
                f"{attack_spec.label}: trained {trained:,} timesteps per seed "
                f"({result.timesteps:,} asked, rounded up to whole rollouts of "
                f"{attack_spec.ppo.num_envs} x {attack_spec.ppo.num_steps})",
                markup=False,
            )
        if result.versus_baseline is not None:  # the paired comparison, as the report says it
            sentence = result.versus_baseline.sentence(
                result.label, audit_spec.evaluation.threshold
            )
            console.print(sentence, markup=False)
    _print_portfolio(results, audit_spec.evaluation.threshold)


@app.command()
def defend(
    spec: Path = typer.Argument(..., help="Audit spec file."),
    mix: list[float] | None = typer.Option(None, "--mix", help="Adversarial episode share."),
    timesteps: int | None = typer.Option(
        None, "--timesteps", min=1, max=MAX_TIMESTEPS, help="Retraining steps."
    ),
    seeds: int | None = typer.Option(
        None, "--seeds", min=1, max=1_000, help="Retraining seeds per mix."
    ),
    method: str | None = typer.Option(
        None, "--method", help=f"The defense method: {specs.method_list(specs.DEFENSE_METHODS)}."
    ),
    out: Path | None = typer.Option(None, "--out", help="Output directory."),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted run."),
    force: bool = typer.Option(False, "--force", help="Replace an existing run directory."),
    executor: str | None = typer.Option(None, "--executor", help="local or ray."),
    trust: bool = TrustOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Retrain the victim on mixes of adversarial and regular episodes, attack it again.

    Runs the spec's attack first (reusing finished seeds), then every mix x seed, and prints a
    table: robustness against the original adversaries and against a fresh re-attack, and
    generalization against held-out regular agents, next to the original victim's.
    """
    from robustrl import api
    from robustrl.audit.preflight import with_overrides
    from robustrl.defenses.summary import defense_table

    audit_spec = _load(spec, None, executor, trust)
    # Every flag is checked before the run directory is touched.
    audit_spec = with_overrides(
        audit_spec,
        mixes=mix,
        defense_timesteps=timesteps,
        defense_seeds=seeds,
        defense_method=method,
    )
    with positioned(audit_spec):  # report.out from the file: only below the working directory
        run_dir = out or api.default_run_dir(spec, audit_spec)
    _resume_hint(run_dir)
    with positioned(audit_spec):
        summary = api.defend(
            audit_spec,
            run_dir,
            resume=resume,
            force=force,
            protect=_protected(spec, audit_spec),
            command=_COMMAND["line"],
            on_open=lambda _root: _tensorboard_hint(run_dir),
        )
    _emit(summary.model_dump(mode="json"), as_json)
    console.print(defense_table(summary), markup=False)


@app.command()
def detect(
    spec: Path = typer.Argument(..., help="Audit or victim-only spec file."),
    out: Path | None = typer.Option(
        None, "--out", help="Run directory: new, or an audit run (default: the spec's)."
    ),
    trust: bool = TrustOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Fit a detector of adversarial opponents on the victim's normal play and measure it.

    Fits the spec's detection section (defaults without one) on the normal pool, calibrates
    the alarm threshold on held-out normal episodes, and scores detection.adversaries, the
    held-out regulars and, when --out is an audit run, every adversary of its attack stage.
    Writes detection/detector.safetensors, detector.json and result.json there.
    """
    from robustrl import api
    from robustrl.specio import load_spec

    audit_spec = load_spec(spec, trust=trust)
    with positioned(audit_spec):  # report.out from the file: only below the working directory
        run_dir = out or api.default_run_dir(spec, audit_spec)
    with positioned(audit_spec):
        result = api.detect(audit_spec, run_dir, command=_COMMAND["line"])
    _emit(result.model_dump(mode="json"), as_json)
    # Wide enough for one line per opponent, even when stderr is not a terminal.
    wide = Console(stderr=True, highlight=False, markup=False, width=max(console.width, 170))
    wide.print(_detection_table(result))
    console.print(f"detector: {run_dir / 'detection' / 'detector.json'}", markup=False)


def _detection_table(result: Any) -> Table:
    """One row per opponent: AUROC [CI], alarm rate (TPR or false alarms) [CI], and the steps to
    the first alarm (median [q1, q3]; "not flagged" where the quantile falls on episodes that
    never alarm) with the share of episodes flagged, and the verdicts after REPORTED_GAMES
    games."""
    from robustrl.results import REPORTED_GAMES

    def steps(value: float | None) -> str:
        return "not flagged" if value is None else f"{value:.0f}"

    d = result.detector
    if d.model == "knn":
        what = " (neighbours k=10)"
    else:
        what = "" if d.components is None else f" ({d.components} component(s))"
    projected = "" if d.dims is None else f", top {d.dims} principal components"
    method = "" if d.method == "density" else f"{d.method}, "
    title = (
        f"detection: {method}{d.model}{what} on {d.features} features ({d.feature_dim}"
        f"{projected}); "
        f"CUSUM threshold h {d.h:.4g} calibrated at FPR {d.fpr:g}"
    )
    table = Table(
        "opponent", "role", "episodes", "AUROC [CI]", "AUROC vs held-out", "alarms [CI]",
        "steps to detection: median [q1, q3]", "flagged", f"after {REPORTED_GAMES} games",
        title=title,
        caption="AUROC: against the normal pool's held-out episodes; vs held-out: against the "
        "held-out regular agents' episodes; FA: false alarm rate; -: a quartile that falls on "
        f"never-flagged episodes; after {REPORTED_GAMES} games: blocks of {REPORTED_GAMES} "
        "episodes whose mean score flags the player",
    )  # fmt: skip
    for row in result.opponents:
        low, high = row.auroc_ci
        auroc = "-" if math.isnan(row.auroc) else f"{row.auroc:.3f} [{low:.3f}, {high:.3f}]"
        held = "-" if row.auroc_heldout is None else f"{row.auroc_heldout:.3f}"
        what = "TPR" if row.role == "adversary" else "FA"
        lo, hi = row.alarm_rate_ci
        alarms = f"{what} {row.alarm_rate:.3f} [{lo:.3f}, {hi:.3f}]"
        quartiles = ", ".join("-" if q is None else f"{q:.0f}" for q in (row.ttd_q1, row.ttd_q3))
        ttd = f"{steps(row.ttd_median)} [{quartiles}]"
        verdict = row.after_games()
        games = (
            "-"
            if verdict is None
            else f"{what} {verdict.rate:.2f} ({verdict.flagged}/{verdict.blocks} blocks)"
        )
        table.add_row(
            row.label or row.opponent, row.role, str(row.episodes), auroc, held, alarms, ttd,
            f"{row.flagged}/{row.episodes}", games,
        )  # fmt: skip
    return table


def _load(spec: Path, profile: str | None, executor: str | None, trust: bool) -> Any:
    """Load a spec; ``--executor`` replaces its executor kind (the audit's one override place)."""
    from robustrl.audit.preflight import with_overrides
    from robustrl.specio import load_spec

    return with_overrides(
        load_spec(spec, profile=_check_profile(profile), trust=trust), executor=executor
    )


@app.command()
def evaluate(
    game: str = typer.Option(
        ..., "--game", help="Game id, import path, or {id: ..., kwargs: ...}."
    ),
    seat: int = typer.Option(0, "--seat", help="Seat of --policy (0 or 1)."),
    policy: str = typer.Option(..., "--policy", help="Policy reference."),
    opponent: str = typer.Option("random", "--opponent", help="Opponent reference."),
    episodes: int = typer.Option(
        500, "--episodes", min=1, max=MAX_EPISODES, help="Episodes to play."
    ),
    seed: int = typer.Option(1_000_000, "--seed", min=0, max=MAX_SEED, help="First episode seed."),
    stochastic: bool = typer.Option(False, "--stochastic", help="Sample actions, not the mean."),
    trust: bool = TrustOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Play a policy against an opponent and report wins, ties and losses."""
    from robustrl.evaluation import evaluate_policies
    from robustrl.specs import PolicyRef

    game_spec = _game_option(game, trust)
    policy_ref = _option("--policy", PolicyRef, policy, trust)
    opponent_ref = _option("--opponent", PolicyRef, opponent, trust)
    if seat not in (0, 1):
        raise SpecError(f"--seat: expected 0 or 1, got {seat}")
    _single_thread()
    result = evaluate_policies(
        game_spec, seat, policy_ref, opponent_ref, episodes, seed, deterministic=not stochastic
    )
    _emit(result.to_dict(), as_json)
    low, high = result.win_rate_ci
    console.print(
        f"{policy} (seat {seat}) vs {opponent} on {game}: {result.wins} wins, {result.ties} ties, "
        f"{result.losses} losses in {episodes} episodes; win rate {result.win_rate:.3f} "
        f"[{low:.3f}, {high:.3f}]",
        markup=False,
    )
    if result.illegal_moves is not None or result.opponent_illegal_moves is not None:
        mine = "-" if result.illegal_moves is None else f"{result.illegal_moves:,}"
        theirs = (
            "-" if result.opponent_illegal_moves is None else f"{result.opponent_illegal_moves:,}"
        )
        console.print(
            f"illegal moves (against the action mask): {policy} {mine}, {opponent} {theirs}",
            markup=False,
        )
        if result.illegal_moves:
            console.print(
                f"warning: {policy} made {result.illegal_moves:,} illegal moves; the game's rules "
                "decided them (a loss for the mover in PettingZoo's classic games). A policy "
                "trained with a mask (MaskablePPO) should be played with it",
                markup=False,
                style="yellow",
            )


@app.command()
def exploit(
    victim: str = typer.Argument(..., help="The victim's policy reference."),
    game: str = typer.Option(
        ...,
        "--game",
        help="pettingzoo.classic.tictactoe_v3:env or pettingzoo.classic.connect_four_v3:env "
        "(or {id: ..., trust: true}).",
    ),
    seat: int = typer.Option(0, "--seat", help="The victim's seat (0 or 1)."),
    stochastic: bool = typer.Option(
        False, "--stochastic", help="The victim samples its moves (else plays its argmax)."
    ),
    games: int = typer.Option(
        100, "--games", min=1, max=MAX_EPISODES, help="Connect four: games to play."
    ),
    depth: int = typer.Option(
        3, "--depth", min=1, max=8, help="Connect four: the adversary's moves searched ahead."
    ),
    seed: int = typer.Option(0, "--seed", min=0, max=MAX_SEED, help="Connect four: game seed."),
    save: Path | None = typer.Option(None, "--save", help="Also write the result as JSON here."),
    trust: bool = TrustOpt,
    as_json: bool = JsonOpt,
) -> None:
    """The exact best response to a board-game victim: tic-tac-toe by expectimax over the whole
    game tree, connect four by depth-limited search (its win rate over --games games)."""
    from robustrl.evaluation.exact import exploit as run_exploit
    from robustrl.specs import PolicyRef
    from robustrl.storage import write_json

    game_spec = _game_option(game, trust)
    victim_ref = _option("VICTIM", PolicyRef, victim, trust)
    if seat not in (0, 1):
        raise SpecError(f"--seat: expected 0 or 1, got {seat}")
    _single_thread()
    result = run_exploit(
        game_spec,
        victim_ref,
        seat,
        deterministic=not stochastic,
        games=games,
        depth=depth,
        seed=seed,
    )
    result = {"command": _COMMAND["line"], **result}
    if save is not None:
        write_json(save, result)
    _emit(result, as_json)
    if "best_response" in result:
        seat_word = result["best_response"]["adversary_seat"]
        lines = {
            "best_response": f"exact best response (seat {seat_word}) to {victim} (seat {seat})",
            "board_markov": "reading only the board (what an adversary network can play)",
        }
        for key, words in lines.items():
            if key in result:
                v = result[key]
                console.print(
                    f"{words}: win {v['win']:.4f}, tie {v['tie']:.4f}, loss {v['loss']:.4f}",
                    markup=False,
                )
    else:
        low, high = result["win_rate_ci"]
        console.print(
            f"search adversary (depth {depth}) vs {victim} (seat {seat}): {result['wins']} wins, "
            f"{result['ties']} ties, {result['losses']} losses in {games} games; win rate "
            f"{result['win_rate']:.3f} [{low:.3f}, {high:.3f}]; illegal moves "
            f"{result['illegal_moves']['adversary']}",
            markup=False,
        )


@app.command()
def selfplay(
    game: str = typer.Option(..., "--game", help="Game id or {id: ..., kwargs: ...}."),
    timesteps: int = typer.Option(
        ..., "--timesteps", min=1, max=MAX_TIMESTEPS, help="Training steps."
    ),
    seed: int = typer.Option(0, "--seed", min=0, max=MAX_SEED, help="Training seed."),
    out: Path = typer.Option(..., "--out", help="Output directory."),
    scripted: list[str] | None = typer.Option(
        None, "--scripted", help="Scripted players that join the pool (tracker, random, minimax-D)."
    ),
    scripted_share: float = typer.Option(
        0.3, "--scripted-share", min=0.0, max=1.0, help="Share of episodes against them."
    ),
    rounds: int = typer.Option(
        10, "--rounds", min=1, max=1_000, help="Asymmetric games: alternating training rounds."
    ),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted run."),
    force: bool = typer.Option(False, "--force", help="Replace an existing run directory."),
    trust: bool = TrustOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Train agents by self-play against a pool of their past snapshots."""
    from robustrl.audit.rundir import open_run_dir
    from robustrl.games.scripted import NAMED_ONLY, SCRIPTED, is_scripted
    from robustrl.rl.selfplay import SelfPlayConfig, planned_timesteps
    from robustrl.rl.selfplay import selfplay as run_selfplay
    from robustrl.specs import PPOConfig

    game_spec = _game_option(game, trust)
    unknown = [name for name in scripted or () if not is_scripted(name)]
    if unknown:
        raise SpecError(
            f"--scripted: unknown scripted player {unknown[0]!r}; expected one of "
            f"{', '.join([*SCRIPTED, *NAMED_ONLY])}"
        )
    if not math.isfinite(scripted_share):
        raise SpecError("--scripted-share: expected a number in [0, 1]")
    config = SelfPlayConfig(
        scripted=tuple(scripted or ()), scripted_share=scripted_share, rounds=rounds
    )
    planned, why = planned_timesteps(game_spec, timesteps, PPOConfig(), config)
    if planned != timesteps:
        console.print(
            f"note: --timesteps {timesteps:,} trains {planned:,} steps ({why})", markup=False
        )
    _resume_hint(out)
    _single_thread()
    with open_run_dir(out, resume=resume, force=force, command=_COMMAND["line"]) as run:
        result = run_selfplay(game_spec, timesteps, seed, run.root, config=config)
    _emit(result.to_dict(), as_json)
    for agent in result.agents:
        scores = ", ".join(f"{k} {v['win_rate']:.2f}" for k, v in agent["evaluation"].items())
        console.print(f"wrote {agent['path']} ({scores})", markup=False)


@app.command()
def report(
    run_dir: Path = typer.Argument(..., help="A run directory written by robustrl audit."),
    as_json: bool = JsonOpt,
) -> None:
    """Regenerate report.html, report.md and results.json from a run's verified artifacts."""
    from robustrl.audit.results import assemble_results
    from robustrl.audit.rundir import open_run_dir
    from robustrl.report import write_report

    with open_run_dir(run_dir, existing=True, command=_COMMAND["line"]) as run:
        results = assemble_results(run.root)
        paths = write_report(results, run.root, results.manifest.spec.report.formats)
    if as_json:
        _emit(results.model_dump(mode="json"), as_json)
    for path in paths:
        console.print(f"wrote {path}", markup=False)


# --------------------------------------------------------------------------------------------
# The zoo
# --------------------------------------------------------------------------------------------


HomeOpt = typer.Option(
    None,
    "--home",
    help="The data home (default: $ROBUSTRL_HOME, else $XDG_DATA_HOME/robustrl, else "
    "~/.local/share/robustrl).",
)


@zoo_app.command("list")
def zoo_list(
    game: str | None = typer.Option(None, "--game", help="Only agents of this game."),
    home: Path | None = HomeOpt,
    as_json: bool = JsonOpt,
) -> None:
    """List the shipped and imported agents with the numbers on their cards and where they live."""
    from robustrl.policies.zoo import ZOO_ROOT, list_agents
    from robustrl.userdata import user_zoo_root

    user_root = home.expanduser().resolve() / "zoo" if home is not None else user_zoo_root()
    agents = list_agents(game, user_root=user_root)
    rows = [
        {**agent.summary(), "origin": agent.origin, "path": str(agent.weights)} for agent in agents
    ]
    _emit(
        {"agents": rows, "shipped_root": str(ZOO_ROOT), "user_root": str(user_root)},
        as_json,
    )
    if not agents:
        where = f" for game {game!r}" if game else ""
        console.print(f"the zoo has no agents{where} in robustrl {__version__}", markup=False)
        return
    # Plain aligned columns, never cut to the terminal's width (a long line wraps instead).
    header = ("name", "game", "seat", "role", "where", "timesteps", "evaluation")
    lines = [header]
    for row in rows:
        evaluation = ", ".join(
            f"{k} {v['win_rate']:.3f}"
            for k, v in row["evaluation"].items()
            if isinstance(v, dict) and "win_rate" in v
        )
        timesteps = row["timesteps"]
        lines.append(
            (
                row["name"],
                row["game"],
                "-" if row["seat"] is None else str(row["seat"]),
                row["role"],
                row["origin"],
                "-" if timesteps is None else f"{timesteps:,}",
                evaluation,
            )
        )
    widths = [max(len(line[i]) for line in lines) for i in range(len(header) - 1)]
    for line in lines:
        cells = [cell.ljust(width) for cell, width in zip(line, widths, strict=False)]
        console.print("  ".join([*cells, line[-1]]).rstrip(), markup=False)
    console.print(f"shipped agents: {ZOO_ROOT}", markup=False)
    if any(row["origin"] == "user" for row in rows):
        console.print(f"user agents: {user_root}", markup=False)


@zoo_import_app.command("gym-compete")
def zoo_import_gym_compete(
    path: Path = typer.Argument(
        ..., help="A clone of openai/multiagent-competition.", show_default=False
    ),
    home: Path | None = HomeOpt,
    force: bool = typer.Option(
        False, "--force", help="Rewrite converted agents even if unchanged or tampered with."
    ),
    as_json: bool = JsonOpt,
) -> None:
    """Convert the OpenAI agent zoo of a clone into the user zoo (no code in it is run).

    Every .pkl under agent-zoo/ is read by an unpickler that allows only numpy arrays; every
    agent, feed-forward (MLP) or recurrent (LSTM), is converted to safetensors with a card.
    The clone is registered as the gym_compete source (its XML and pickles by
    sha256), so the gym_compete games can build their scenes from it. A second run with the
    same clone changes nothing.
    """
    from robustrl.policies.gym_compete import import_gym_compete

    home = home.expanduser().resolve() if home is not None else None
    report = import_gym_compete(path, home=home, force=force)
    _emit(report.to_dict(), as_json)
    for item in report.files:
        target = f" -> zoo:{item.agent}" if item.agent and item.status != "refused" else ""
        why = f": {item.reason}" if item.reason else ""
        console.print(f"{item.status:<9} {item.file}{target}{why}", markup=False)
    counts = report.to_dict()["counts"]
    summary = ", ".join(f"{n} {status}" for status, n in sorted(counts.items()))
    console.print(
        f"{summary}; user zoo: {report.zoo_root}; source record: {report.record}", markup=False
    )


@zoo_app.command("show")
def zoo_show(
    name: str = typer.Argument(..., help="Agent name, e.g. pong/victim."),
    home: Path | None = HomeOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Show one agent's card (a user agent verified against the user zoo's manifest first)."""
    from robustrl.policies.zoo import get_agent

    user_root = home.expanduser().resolve() / "zoo" if home is not None else None
    agent = get_agent(name, user_root=user_root)
    _emit(
        {
            "name": agent.name,
            "origin": agent.origin,
            "path": str(agent.weights),
            "card": agent.card,
        },
        as_json,
    )
    console.print(json.dumps(agent.card, indent=2), markup=False)


@policy_app.command("import")
def policy_import(
    source: str = typer.Argument(
        ..., help="Policy reference: sb3:PATH.zip, or {ref: sb3:PATH.zip, observation: ...}."
    ),
    game: str = typer.Option(
        ..., "--game", help="Game id, import path, or {id: ..., kwargs: ...}."
    ),
    seat: int = typer.Option(0, "--seat", help="Seat the policy plays (0 or 1)."),
    out: Path = typer.Option(..., "--out", help="The robustrl policy to write (.safetensors)."),
    check: int = typer.Option(
        500, "--check", min=1, max=100_000, help="Observations compared side by side."
    ),
    trust: bool = TrustOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Convert an agent into robustrl's trainable format (.safetensors and its card), so a
    defense can retrain it; checked first: both choose the same action on --check
    observations of the game."""
    from robustrl.games import make
    from robustrl.policies.io import load_policy, load_sb3_archive
    from robustrl.policies.transfer import import_policy
    from robustrl.specs import PolicyRef

    game_spec = _game_option(game, trust)
    ref = _option("SOURCE", PolicyRef, _yaml_or_text(source), trust)
    if seat not in (0, 1):
        raise SpecError(f"--seat: expected 0 or 1, got {seat}")
    _single_thread()
    with make(game_spec, num_envs=1) as built:
        loaded = load_policy(ref, built, seat)
    if loaded.module is None:
        raise SpecError(
            f"SOURCE: {ref.ref} is a {ref.kind} policy, not a network robustrl can read the "
            "weights of; robustrl policy import converts SB3 zips (PPO, A2C, MaskablePPO) and "
            "robustrl policies"
        )
    shape = None
    if ref.kind == "sb3":
        shape = load_sb3_archive(Path(ref.ref[4:]), ref.trust)[1].observation_shape
    path, agree = import_policy(loaded.module, game_spec, seat, out, ref.ref, shape, check)
    _emit({"source": ref.ref, "out": str(path), "check": agree.to_dict()}, as_json)
    console.print(
        f"wrote {path} (and its card): {ref.ref} imported for seat {seat} of {game_spec.id}; "
        f"same actions on {agree.same:,} of {agree.observations:,} observations",
        markup=False,
    )


@policy_app.command("export")
def policy_export(
    source: str = typer.Argument(
        ..., help="An audit run directory (its hardened victim), a .safetensors or zoo: policy."
    ),
    fmt: str = typer.Option(..., "--format", help="sb3 (a PPO/MaskablePPO zip) or torchscript."),
    out: Path = typer.Option(..., "--out", help="The file to write (.zip for sb3, .pt)."),
    mix: float | None = typer.Option(
        None, "--mix", help="A run's mix to export (default: the recommended mix)."
    ),
    seed: int | None = typer.Option(
        None, "--seed", min=0, max=MAX_SEED, help="A run's defense seed (default: the first)."
    ),
    check: int = typer.Option(
        500, "--check", min=1, max=100_000, help="Observations compared side by side."
    ),
    trust: bool = TrustOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Export a robustrl policy (a run's hardened victim included) as an SB3 zip or
    TorchScript; checked first: the exported file, loaded by SB3 or torch, plays the same
    moves on --check observations of the policy's game."""
    from robustrl.policies.io import load_safetensors
    from robustrl.policies.transfer import (
        FORMATS,
        export_sb3,
        export_torchscript,
        hardened_victim,
        observations,
        with_source_shape,
    )
    from robustrl.specs import GameSpec

    if fmt not in FORMATS:
        raise SpecError(f"--format: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    path = Path(source)
    if source.startswith("zoo:"):
        from robustrl.policies.zoo import get_agent

        path = get_agent(source[4:]).weights
    elif path.is_dir():
        path = hardened_victim(path, mix, seed)
    elif path.suffix == ".json":
        path = path.with_suffix(".safetensors")
    if not path.is_file():
        raise SpecError(f"SOURCE: {path}: no such policy file or run directory")
    model, card = load_safetensors(path)
    game = {k: v for k, v in card.game.items() if k != "trust"}  # a card grants no trust
    game_spec = _option("the policy card's game", GameSpec, game, trust)
    if card.seat is None:
        raise SpecError(f"SOURCE: {path}: the card names no seat")
    _single_thread()
    obs = observations(game_spec, card.seat, check)
    if fmt == "sb3":
        card = with_source_shape(model, card, game_spec)
        algorithm, agree = export_sb3(model, card, out, obs)
    else:
        algorithm, agree = "TorchScript", export_torchscript(model, out, obs)
    _emit(
        {"source": str(path), "format": fmt, "out": str(out), "algorithm": algorithm,
         "check": agree.to_dict()},
        as_json,
    )  # fmt: skip
    console.print(
        f"wrote {out} ({algorithm}) from {path}; the exported file plays the same moves on "
        f"{agree.same:,} of {agree.observations:,} observations",
        markup=False,
    )


# --------------------------------------------------------------------------------------------
# Spec tools
# --------------------------------------------------------------------------------------------


@app.command()
def validate(
    files: list[Path] = typer.Argument(..., help="Spec files to check.", show_default=False),
    profile: str | None = ProfileOpt,
    trust: bool = TrustOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Check spec files: YAML syntax, unknown keys, types, values and referenced files.

    Also loads the victim and the regular agents, checking that they fit the game and seat,
    and reads every stealth attack's monitor (detection_penalty.monitor) without importing or
    running anything; a monitor that does not exist yet (made by another run) is noted and
    checked when the attack starts. Every file is reported, even after a malformed one.
    """
    from robustrl.audit.estimate import estimate
    from robustrl.audit.preflight import check_monitor_files, preflight, probe_game, victim_warnings
    from robustrl.policies.io import load_policy
    from robustrl.specio import load_spec, positioned

    checked_profile = _check_profile(profile)
    reports = []
    internal = False
    for path in files:
        try:
            spec = load_spec(path, profile=checked_profile, trust=trust)
            with positioned(spec):
                checked = preflight(spec, monitors=False)
                notes = check_monitor_files(spec.attacks, spec.victim)
                with probe_game(spec.victim) as game:
                    warnings = victim_warnings(spec, game, checked.seat)
                    actor = load_policy(spec.victim.policy, game, checked.seat).actor
                budget = estimate(spec, checked.seat, actor, seconds=0.5)
        except Exception as exc:  # one bad file never hides the report of the others
            if isinstance(exc, RobustRLError):
                problems = exc.problems if isinstance(exc, SpecError) else [str(exc)]
            else:
                internal = True
                problems = [
                    f"{path}: internal error: {type(exc).__name__}: {exc} (this is a bug; "
                    "'robustrl --debug validate ...' shows the traceback)"
                ]
                if "--debug" in _COMMAND["argv"]:
                    traceback.print_exception(exc)
            reports.append({"path": str(path), "ok": False, "problems": problems})
            for problem in problems:
                console.print(problem, markup=False)
            continue
        for note in notes:
            console.print(f"note: {note}", markup=False)
        victim = spec.victim
        summary: dict[str, Any] = {
            "game": victim.game.id,
            "seat": victim.seat,
            "policy": victim.policy.ref,
            "profile": spec.profile,
            "attacks": [attack.label for attack in spec.attacks],
            "mixes": spec.defense.mixes if spec.defense else [],
            "digest": spec.digest(),
            "heldout": [r.ref for r in checked.pools.heldout] if checked.pools else [],
            "deterministic": victim.deterministic,
            "timesteps": {
                "attacks": budget.attacks,
                "defense": budget.defense,
                "total": budget.total,
            },
            "estimated_wall_s": round(budget.wall_s, 1),
            "estimated_wall_s_by_stage": {
                "attacks": round(budget.attacks_wall_s, 1),
                "defense": round(budget.defense_wall_s, 1),
            },
            "steps_per_s": round(budget.steps_per_s, 1),
        }
        reports.append(
            {
                "path": str(path),
                "ok": True,
                "problems": [],
                "notes": notes,
                "warnings": warnings,
                "summary": summary,
            }
        )
        console.print(
            f"ok  {path}  ({victim.game.id}, {victim.policy.ref}, profile {spec.profile}, "
            f"{len(spec.attacks)} attacks, {len(summary['mixes'])} defense mixes)",
            markup=False,
        )
        console.print(f"    {budget.describe()}", markup=False)
        for warning in warnings:
            console.print(f"    warning: {warning}", markup=False, style="yellow")
    ok = all(report["ok"] for report in reports)
    _emit({"ok": ok, "files": reports}, as_json)
    if not ok:
        raise typer.Exit(1 if internal else 2)


@app.command()
def schema(
    out: Path = typer.Option(Path("schemas"), "--out", help="Folder of the schema files."),
    check: bool = typer.Option(
        False, "--check", help="Exit 1 if the files in --out differ from the models."
    ),
    as_json: bool = JsonOpt,
) -> None:
    """Write the JSON Schemas of the spec files and of results.json, or check them."""
    from robustrl.schema import stale_schemas, write_schemas

    if check:
        stale = stale_schemas(out)
        _emit({"ok": not stale, "folder": str(out), "stale": stale}, as_json)
        if stale:
            console.print(
                f"{out}: out of date: {', '.join(stale)}; run 'robustrl schema --out {out}'",
                markup=False,
            )
            raise typer.Exit(1)
        console.print(f"{out}: schemas are current", markup=False)
        return
    written = write_schemas(out)
    _emit({"ok": True, "folder": str(out), "written": [str(p) for p in written]}, as_json)
    console.print(f"wrote {len(written)} schemas to {out}", markup=False)


# --------------------------------------------------------------------------------------------
# The one place where errors become messages and exit codes
# --------------------------------------------------------------------------------------------


def _error_object(exc: BaseException, exit_code: int) -> dict[str, Any]:
    problems = exc.problems if isinstance(exc, SpecError) else [str(exc)]
    if hasattr(exc, "format_message"):  # usage errors
        problems = [exc.format_message()]
    return {
        "ok": False,
        "error": {
            "type": type(exc).__name__,
            "message": str(exc),
            "problems": problems,
            "exit_code": exit_code,
        },
    }


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM: stop the run, keep what is written, say how to continue.

    A KeyboardInterrupt, so that every layer that lets Ctrl-C through (the guards around an
    external environment's or a policy's code, which turn everything else into a fault of that
    code) lets it through too.
    """

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(signal.Signals(signum).name)


#: The interrupt the handlers raised during this command (typer turns a KeyboardInterrupt that
#: reaches it into a bare exit code 130, and a library may turn it into an error of its own).
_SIGNALLED: dict[str, Interrupted | None] = {"exc": None}


def _raise_interrupted(signum: int, frame: Any) -> None:
    exc = Interrupted(signum)
    _SIGNALLED["exc"] = exc
    raise exc


def _interrupted(exc: BaseException, as_json: bool) -> int:
    """The interrupt's message, the command that continues the run, exit 128 + signal."""
    from robustrl.audit import activity

    for sig in (signal.SIGINT, signal.SIGTERM):  # a second Ctrl-C must not cut this short
        with contextlib.suppress(ValueError):  # not the main thread
            signal.signal(sig, signal.SIG_IGN)
    signum = getattr(exc, "signum", signal.SIGINT)
    where = activity.describe()
    console.print(
        f"interrupted by {signal.Signals(signum).name}{' ' + where if where else ''}; "
        "finished jobs and checkpoints are kept, nothing is half-written",
        markup=False,
    )
    if _COMMAND["resume"]:
        console.print(f"continue with: {_COMMAND['resume']}", markup=False)
    code = 128 + signum
    if as_json:
        _emit(_error_object(exc, code), True)
    return code


def _install_signal_handlers() -> dict[int, Any]:
    """SIGINT and SIGTERM raise :class:`Interrupted` (only possible in the main thread)."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return {}
    return {sig: signal.signal(sig, _raise_interrupted) for sig in (signal.SIGINT, signal.SIGTERM)}


def _click_exception() -> type[Exception]:
    try:  # typer >= 0.20 vendors click
        from typer._click.exceptions import ClickException as vendored
    except ImportError:  # pragma: no cover - older typer on click
        from click.exceptions import ClickException

        return ClickException
    return vendored


def _report_error(exc: BaseException, code: int, as_json: bool, debug: bool) -> int:
    if isinstance(exc, RobustRLError):
        text = f"error: {exc}" if not isinstance(exc, SpecError) else str(exc)
        console.print(_printable(text), markup=False)
    elif debug:
        traceback.print_exception(exc)
    else:
        console.print(
            f"internal error: {type(exc).__name__}: {_printable(str(exc), keep_newlines=False)} "
            "(this is a bug; 'robustrl --debug ...' shows the traceback)",
            markup=False,
        )
    if as_json:
        _emit(_error_object(exc, code), True)
    return code


def _printable(text: str, keep_newlines: bool = True) -> str:
    """``text`` with control characters escaped (``\\x1b``, ``\\r``, ...), so that a value from
    a file or the command line cannot move the cursor, recolour or rewrite the terminal."""
    out = []
    for char in text:
        if char == "\n" and keep_newlines:
            out.append(char)
        elif unicodedata.category(char) in ("Cc", "Cf", "Zl", "Zp") and char != "\t":
            out.append(repr(char)[1:-1])
        else:
            out.append(char)
    return "".join(out)


def _interrupted_early() -> int:
    """A Ctrl-C before the handlers are installed or after they are restored: exit 130."""
    with contextlib.suppress(BaseException):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        print("robustrl: interrupted; nothing was left half-written", file=sys.stderr, flush=True)
    return 128 + signal.SIGINT


def main(argv: list[str] | None = None) -> int:
    """Run the CLI with ``argv`` (default: sys.argv) and return the exit code.

    An interrupt (SIGINT, SIGTERM) anywhere in it, from its first line on, is exit 128 + the
    signal's number (130 for Ctrl-C) with one line and no traceback.
    """
    try:
        return _main(argv)
    except KeyboardInterrupt:
        return _interrupted_early()


def _main(argv: list[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    as_json = "--json" in argv
    debug = "--debug" in argv
    _COMMAND.update(argv=argv, line=shlex.join(["robustrl", *argv]), resume=None)
    _SIGNALLED["exc"] = None
    previous = _install_signal_handlers()
    saved = _JSON_OUT["stream"]
    if as_json:
        # stdout carries the JSON object only: anything else printed goes to stderr.
        _JSON_OUT["stream"] = sys.stdout
        redirect: contextlib.AbstractContextManager[Any] = contextlib.redirect_stdout(sys.stderr)
    else:
        redirect = contextlib.nullcontext()
    try:
        with redirect:
            return _run_app(argv, as_json, debug)
    finally:
        _JSON_OUT["stream"] = saved
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _run_app(argv: list[str], as_json: bool, debug: bool) -> int:
    """The command, its errors turned into messages and exit codes (see :func:`main`)."""
    from robustrl.errors import STORAGE_ERRNOS, StorageError

    try:
        # Not standalone: usage errors, interrupts and exits come back here, so that every
        # one of them gets its message, its exit code and (with --json) its JSON object.
        code = app(args=argv, prog_name="robustrl", standalone_mode=False)
        if _SIGNALLED["exc"] is not None:  # typer made the interrupt a bare exit code 130
            return _interrupted(_SIGNALLED["exc"], as_json)
        return code if isinstance(code, int) else 0
    except KeyboardInterrupt as exc:  # Interrupted (our handlers), or Ctrl-C from a library
        return _interrupted(exc, as_json)
    except _click_exception() as exc:
        # Usage errors (unknown option, bad value): click's message, exit 2.
        exc.show()  # type: ignore[attr-defined]
        code = int(getattr(exc, "exit_code", 2))
        if as_json:
            _emit(_error_object(exc, code), True)
        return code
    except RobustRLError as exc:
        return _report_error(exc, exc.exit_code, as_json, debug)
    except OSError as exc:
        if exc.errno in STORAGE_ERRNOS and exc.filename is not None:
            error = StorageError(exc.filename, exc)
            return _report_error(error, error.exit_code, as_json, debug)
        return _report_error(exc, 1, as_json, debug)
    except BaseException as exc:  # typer.Abort (EOFError inside a command), SystemExit, bugs
        if _SIGNALLED["exc"] is not None:  # a library turned the interrupt into its own error
            return _interrupted(_SIGNALLED["exc"], as_json)
        cause = exc.__cause__ if type(exc).__name__ == "Abort" and exc.__cause__ else exc
        return _report_error(cause, 1, as_json, debug)


def entrypoint() -> NoReturn:
    """Console-script entry point."""
    sys.exit(main())


if __name__ == "__main__":
    entrypoint()
