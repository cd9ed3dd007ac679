"""The public Python API: the same machinery as the command line, returning typed results."""

from __future__ import annotations

from pathlib import Path

from pydantic import ValidationError

from robustrl.errors import SpecError
from robustrl.specs import AttackMethod, AttackSpec, AuditSpec


def default_run_dir(spec_path: str | Path | None, spec: AuditSpec) -> Path:
    """``report.out`` if the spec sets it, else ``runs/<spec file stem>``."""
    if spec.report.out is not None:
        return Path(spec.report.out)
    stem = Path(spec_path).stem if spec_path is not None else "audit"
    return Path("runs") / stem


def select_attacks(
    spec: AuditSpec,
    method: AttackMethod | None = None,
    timesteps: int | None = None,
    seed: int | None = None,
    seeds: int | None = None,
) -> list[AttackSpec]:
    """The spec's attacks (only those of ``method``, or a default one of it), with overrides."""
    attacks = list(spec.attacks)
    if method is not None:
        attacks = [a for a in attacks if a.method == method] or [AttackSpec(method=method)]
    overrides = {
        k: v
        for k, v in {"timesteps": timesteps, "seed": seed, "seeds": seeds}.items()
        if v is not None
    }
    out = []
    for attack in attacks:
        try:
            out.append(AttackSpec.model_validate({**attack.model_dump(), **overrides}))
        except ValidationError as exc:
            problems = [f"--{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors()]
            raise SpecError(problems) from exc
    return out


def attack(
    spec: AuditSpec,
    out: str | Path,
    method: AttackMethod | None = None,
    timesteps: int | None = None,
    seed: int | None = None,
    seeds: int | None = None,
    resume: bool = True,
    progress: bool = True,
) -> list:
    """Run the spec's attacks against its victim; results land in ``out/attacks/<label>/``."""
    from robustrl.attacks.runner import run_attack

    results = []
    for chosen in select_attacks(spec, method, timesteps, seed, seeds):
        target = Path(out) / "attacks" / chosen.label
        results.append(run_attack(spec.victim, chosen, spec.evaluation, target, resume, progress))
    return results
