"""The public Python API: the command line's machinery (the audit's stages), typed results.

Every function checks its inputs before it writes anything (:mod:`robustrl.audit.preflight`),
opens and locks its run directory (:mod:`robustrl.audit.rundir`), and runs the stages of
:mod:`robustrl.audit.run` there.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from robustrl.evaluation import evaluate_policies
from robustrl.specs import AttackMethod, AuditSpec

#: ``robustrl.evaluate``: the machinery of ``robustrl evaluate`` under the command's name.
evaluate = evaluate_policies

if TYPE_CHECKING:
    from robustrl.attacks.training import AttackResult
    from robustrl.audit.rundir import RunDir
    from robustrl.defenses.summary import DefenseResult


def default_run_dir(spec_path: str | Path | None, spec: AuditSpec) -> Path:
    """``report.out`` if the spec sets it, else ``runs/<spec file stem>``."""
    if spec.report.out is not None:
        return Path(spec.report.out)
    stem = Path(spec_path).stem if spec_path is not None else "audit"
    return Path("runs") / stem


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
) -> DefenseResult:
    """Harden the spec's victim on its mix grid against its attack, re-attack, evaluate.

    Runs (or reuses) the attack first. Results land in ``out/defense/``.
    """
    from robustrl.audit import run
    from robustrl.audit.preflight import preflight, with_overrides
    from robustrl.defenses.summary import DefenseResult
    from robustrl.errors import SpecError

    spec = with_overrides(spec, mixes=mixes, defense_timesteps=timesteps, defense_seeds=seeds)
    if spec.defense is None:
        raise SpecError("defense: the spec has no defense section (defense: null)")
    checked = preflight(spec)  # bad input is refused before anything is written
    with _run_dir(spec, out, resume, force, protect, command) as opened:
        summary = run.defend(spec, opened.root, checked, progress=progress)
    return DefenseResult(**summary)


@dataclass
class AuditResult:
    """A finished audit: the content of its ``results.json``, with typed parts."""

    verdict: dict[str, Any]
    victim: dict[str, Any]
    baseline: dict[str, Any]
    attacks: list[dict[str, Any]]
    defense: DefenseResult | None
    saliency: dict[str, Any] | None
    filmstrip: dict[str, Any] | None
    manifest: dict[str, Any]
    format: str = "robustrl-results/1"

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> AuditResult:
        """Rebuild from ``results.json``."""
        from robustrl.defenses.summary import DefenseResult

        fields = dict(data)
        if fields.get("defense") is not None:
            fields["defense"] = DefenseResult(**fields["defense"])
        return cls(**fields)

    def to_dict(self) -> dict[str, Any]:
        """The content of ``results.json``."""
        data = {k: getattr(self, k) for k in self.__dataclass_fields__}
        if self.defense is not None:
            data["defense"] = self.defense.to_dict()
        return data


def audit(
    spec: AuditSpec,
    out: str | Path | None = None,
    resume: bool = True,
    progress: bool = True,
    force: bool = False,
    protect: Sequence[str | Path] = (),
    command: str | None = None,
) -> AuditResult:
    """Run the whole audit (baseline, attacks, defense, re-attacks, report) into ``out``.

    ``out`` defaults to the spec's ``report.out`` or ``runs/audit``. Finished, verified jobs
    found there are reused, interrupted ones continue from their checkpoints; the directory is
    locked while the audit runs.
    """
    from robustrl.audit import run
    from robustrl.audit.preflight import preflight

    target = Path(out) if out is not None else default_run_dir(None, spec)
    checked = preflight(spec)  # bad input is refused before anything is written
    with _run_dir(spec, target, resume, force, protect, command) as opened:
        results = run.audit(spec, opened.root, checked, progress=progress)
    return AuditResult.from_dict(results)
