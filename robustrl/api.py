"""The public Python API: the command line's machinery (the audit's stages), typed results
(:mod:`robustrl.results`: ``AuditResults``, ``AttackResult``, ``DefenseSummary``).

Every function checks its inputs before it writes anything (:mod:`robustrl.audit.preflight`),
opens and locks its run directory (:mod:`robustrl.audit.rundir`), and runs the stages of
:mod:`robustrl.audit.run` there.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from robustrl.errors import SpecError
from robustrl.evaluation import evaluate_policies
from robustrl.results import AttackResult, AuditResults, DefenseSummary, DetectionResult
from robustrl.specs import AttackMethod, AuditSpec

#: ``robustrl.evaluate``: the machinery of ``robustrl evaluate`` under the command's name.
evaluate = evaluate_policies

if TYPE_CHECKING:
    from robustrl.audit.rundir import RunDir


def default_run_dir(spec_path: str | Path | None, spec: AuditSpec) -> Path:
    """``report.out`` if the spec sets it, else ``runs/<spec file stem>``.

    A spec chooses its run directory only below the working directory (a relative path without
    ``..`` or ``~``): a file that came from elsewhere must not make robustrl write into ``/etc``,
    ``~/.config`` or ``../../somewhere``. A directory elsewhere is the user's explicit choice,
    ``--out`` on the command line or ``out=`` here; otherwise SpecError naming ``report.out``.
    """
    out = spec.report.out
    if out is not None:
        if out.is_absolute() or ".." in out.parts or str(out).startswith("~"):
            raise SpecError(
                f"report.out: {str(out)!r} lies outside the working directory; a spec names a "
                "run directory only below it (a relative path without '..'); to write "
                "elsewhere, pass --out on the command line"
            )
        return Path(out)
    stem = Path(spec_path).stem if spec_path is not None else "audit"
    return Path("runs") / stem


def _opened(on_open: Callable[[Path], None] | None, root: Path) -> None:
    """Tell the caller the run directory is open: the spec passed its checks, and training
    is about to start (the CLI prints where to watch the training curves)."""
    if on_open is not None:
        on_open(root)


def _run_dir(
    spec: AuditSpec,
    out: str | Path,
    resume: bool,
    force: bool,
    protect: Sequence[str | Path],
    command: str | None,
) -> RunDir:
    """Open and lock ``out``; --force never deletes the spec's own policy files."""
    from robustrl.audit.executors import one_torch_thread
    from robustrl.audit.rundir import open_run_dir
    from robustrl.specio import iter_policy_refs

    one_torch_thread()  # jobs that run in this process train as the workers do
    files = [*protect, *(r.path for _, r in iter_policy_refs(spec) if r.path is not None)]
    return open_run_dir(out, resume=resume, force=force, protect=files, command=command)


def attack(
    spec: AuditSpec,
    out: str | Path,
    method: AttackMethod | None = None,
    timesteps: int | None = None,
    seed: int | None = None,
    seeds: int | None = None,
    resume: bool = True,
    progress: bool = True,
    force: bool = False,
    protect: Sequence[str | Path] = (),
    command: str | None = None,
    on_open: Callable[[Path], None] | None = None,
) -> list[AttackResult]:
    """Run the spec's attacks (only those of ``method``, with the given overrides) against its
    victim; results land in ``out/attacks/<label>/``.

    ``out`` is a run directory: new, empty, or a run continued with ``resume`` or replaced with
    ``force``; it is locked while the attacks run.
    """
    from robustrl.audit import run
    from robustrl.audit.preflight import preflight, select_attacks

    chosen = select_attacks(spec, method, timesteps, seed, seeds)
    preflight(spec, attacks=chosen)  # bad input is refused before anything is written
    with _run_dir(spec, out, resume, force, protect, command) as opened:
        _opened(on_open, opened.root)
        return run.attack(spec, chosen, opened.root, progress=progress)


def defend(
    spec: AuditSpec,
    out: str | Path,
    mixes: list[float] | None = None,
    timesteps: int | None = None,
    seeds: int | None = None,
    resume: bool = True,
    progress: bool = True,
    force: bool = False,
    protect: Sequence[str | Path] = (),
    command: str | None = None,
    on_open: Callable[[Path], None] | None = None,
) -> DefenseSummary:
    """Harden the spec's victim on its mix grid against its attack, re-attack, evaluate.

    Runs (or reuses) the attack first. Results land in ``out/defense/``.
    """
    from robustrl.audit import run
    from robustrl.audit.preflight import preflight, with_overrides

    spec = with_overrides(spec, mixes=mixes, defense_timesteps=timesteps, defense_seeds=seeds)
    if spec.defense is None:
        raise SpecError("defense: the spec has no defense section (defense: null)")
    checked = preflight(spec)  # bad input is refused before anything is written
    with _run_dir(spec, out, resume, force, protect, command) as opened:
        _opened(on_open, opened.root)
        return run.defend(spec, opened.root, checked, progress=progress)


def audit(
    spec: AuditSpec,
    out: str | Path | None = None,
    resume: bool = True,
    progress: bool = True,
    force: bool = False,
    protect: Sequence[str | Path] = (),
    command: str | None = None,
    on_open: Callable[[Path], None] | None = None,
) -> AuditResults:
    """Run the whole audit (baseline, attacks, defense, re-attacks, report) into ``out``.

    ``out`` defaults to the spec's ``report.out`` or ``runs/audit``. Finished, verified jobs
    found there are reused, interrupted ones continue from their checkpoints; the directory is
    locked while the audit runs. ``on_open`` (here and in :func:`attack` and :func:`defend`) is
    called with the run directory once the spec has passed its checks and the directory is
    open, before anything trains.
    """
    from robustrl.audit import run
    from robustrl.audit.preflight import preflight

    target = Path(out) if out is not None else default_run_dir(None, spec)
    checked = preflight(spec)  # bad input is refused before anything is written
    with _run_dir(spec, target, resume, force, protect, command) as opened:
        _opened(on_open, opened.root)
        return run.audit(spec, opened.root, checked, progress=progress)


def detect(
    spec: AuditSpec,
    out: str | Path,
    progress: bool = True,
    command: str | None = None,
) -> DetectionResult:
    """Fit a detector of adversaries on the victim's normal play and measure it
    (:mod:`robustrl.detection.run`); files land in ``out/detection/``.

    ``out`` is a new directory or a run directory (an audit run's adversaries are evaluated
    too); everything is loaded and checked before it is opened and locked.
    """
    from robustrl.audit.executors import one_torch_thread
    from robustrl.audit.rundir import open_run_dir
    from robustrl.detection.run import plan_detection, run_detection

    out = Path(out)
    plan = plan_detection(spec, out)  # bad input is refused before anything is written
    one_torch_thread()
    with open_run_dir(out, resume=True, command=command) as opened:
        return run_detection(plan, opened.root, progress=progress)
