"""Stage ``results``: the verdict, the manifest, and ``results.json`` assembled from a run's
verified artifacts (what ``robustrl report`` rebuilds the report from).
"""

from __future__ import annotations

import platform
import time
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from robustrl._version import __version__
from robustrl.audit.context import RunContext
from robustrl.audit.jobs import RESULT, JobFolder
from robustrl.errors import ArtifactError
from robustrl.migrations import upgrade
from robustrl.results import (
    MANIFEST_FORMAT,
    RESULTS_FORMAT,
    AttackResult,
    AuditResults,
    Baseline,
    DefenseSummary,
    DetectionResult,
    Manifest,
    Verdict,
    first_problem,
)
from robustrl.specs import AuditSpec
from robustrl.storage import inside, read_json, sha256_file, write_json

MANIFEST = "manifest.json"


def write_manifest(
    ctx: RunContext, seat: int | None = None, wall_s: float | None = None, complete: bool = True
) -> dict[str, Any]:
    """``manifest.json``: the spec, versions, job folders, summary digests and stage timings.

    ``complete=False``: written after a stage of an audit that goes on, listing only the jobs
    finished so far, so that ``robustrl report`` can report a run stopped later."""
    import numpy
    import torch

    folders = sorted(
        p.parent.relative_to(ctx.out).as_posix() for p in ctx.out.rglob("job.json") if p.is_file()
    )
    if not complete:
        folders = [rel for rel in folders if _finished(ctx.out, rel)]
    manifest = {
        "format": MANIFEST_FORMAT,
        "robustrl": __version__,
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": numpy.__version__,
        "platform": platform.platform(),
        "spec": ctx.spec.model_dump(mode="json"),
        "spec_digest": ctx.spec.digest(),
        "jobs": folders,
        "summaries": dict(sorted(ctx.summaries.items())),
        "victim_seat": seat,
        "executor": ctx.spec.executor.model_dump(mode="json"),
        "stages": [stage.__dict__ for stage in ctx.stages],
        "artifacts": ctx.artifacts,
        "wall_s": None if wall_s is None else round(wall_s, 2),
        "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "complete": complete,
    }
    typed = Manifest.model_validate(manifest)  # what results.json embeds, checked when written
    write_json(ctx.out / MANIFEST, typed.model_dump(mode="json"))
    return manifest


def _finished(out: Path, rel: str) -> bool:
    """Whether the job in folder ``rel`` of run ``out`` finished and verifies."""
    try:
        key = read_json(inside(out, rel) / "job.json", "job record")["key"]
    except (ArtifactError, KeyError, TypeError):
        return False
    return JobFolder(out, rel, key).inspect().state == "done"


def read_manifest(out: Path) -> dict[str, Any]:
    """The run's manifest; ArtifactError naming it when it is missing or damaged."""
    path = out / MANIFEST
    if not path.is_file():
        raise ArtifactError(
            f"{out}: has no {MANIFEST} (the audit did not finish); rerun it with --resume"
        )
    manifest = read_json(path, "run manifest")
    if not isinstance(manifest, dict) or not isinstance(manifest.get("spec"), dict):
        raise ArtifactError(f"{path}: the run manifest is malformed; rerun the audit with --resume")
    # A manifest of an older format is migrated before its spec is read (a /1 run's guided
    # attacks ran every epoch: term_epochs null, not today's default).
    upgraded: dict[str, Any] = upgrade("manifest", manifest, path)
    # The fields verify_run walks before the whole manifest is validated (as results.json).
    for name, ok in (
        ("jobs", _strings(upgraded.get("jobs", []))),
        ("summaries", _string_map(upgraded.get("summaries", {}))),
        ("artifacts", _string_map(upgraded.get("artifacts", {}))),
    ):
        if not ok:
            raise ArtifactError(
                f"{path}: {name}: the run manifest is malformed; rerun the audit with --resume"
            )
    return upgraded


def _strings(value: Any) -> bool:
    return isinstance(value, list) and all(isinstance(item, str) for item in value)


def _string_map(value: Any) -> bool:
    return isinstance(value, dict) and all(isinstance(item, str) for item in value.values())


def verify_run(out: str | Path) -> dict[str, Any]:
    """Check every finished job and stage summary of a run against its recorded digests.

    Returns the manifest; ArtifactError naming the first file that does not verify (a
    hardened victim, an adversary, a result), so a report is never built from damaged files.
    """
    out = Path(out)
    manifest = read_manifest(out)
    problems = []
    for rel in manifest.get("jobs", []):
        record_path = inside(out, rel) / "job.json"
        try:
            record = read_json(record_path, "job record")
            key = record["key"]
        except (ArtifactError, KeyError, TypeError):
            problems.append(f"{record_path}: the job record is missing or damaged")
            continue
        found = JobFolder(out, rel, key).inspect()
        if found.state != "done":
            problems += [f"{path}: {problem}" for path, problem in found.problems] or [
                f"{inside(out, rel)}: the job did not finish"
            ]
    for rel, digest in manifest.get("summaries", {}).items():
        path = inside(out, rel)
        if not path.is_file() or sha256_file(path) != digest:
            problems.append(f"{path}: does not match the digest in {MANIFEST}")
    # A damaged job is also named by every later job that used it: name each file once.
    problems = list(dict.fromkeys(problems))
    if problems:
        shown = "\n  ".join(problems[:10])
        more = f"\n  ... and {len(problems) - 10} more" if len(problems) > 10 else ""
        raise ArtifactError(
            f"{out}: files of this run fail verification:\n  {shown}{more}\nrerun the audit "
            "with --resume to recompute them"
        )
    return manifest


def assemble_results(out: str | Path) -> AuditResults:
    """``results.json`` rebuilt from a run directory's verified artifacts (``robustrl report``).

    ArtifactError when the run's files do not verify, or do not fit the results' models (a run
    written by an older robustrl).
    """
    out = Path(out)
    manifest = verify_run(out)
    try:
        spec = AuditSpec.model_validate(manifest["spec"])
    except ValidationError as exc:
        raise ArtifactError(
            f"{out / MANIFEST}: its spec does not fit this robustrl ({first_problem(exc)}); it "
            "was written by an older robustrl: rerun the audit into a new run directory"
        ) from exc

    def read(rel: str, what: str) -> Any:
        path = inside(out, rel)
        if not path.is_file():
            raise ArtifactError(f"{out}: the {what} result is missing ({path}); rerun the audit")
        return read_json(path, f"{what} result")

    artifacts = manifest.get("artifacts", {})
    showcase_path = inside(out, artifacts.get("showcase", "showcase")) / RESULT
    showcase = read_json(showcase_path, "showcase") if showcase_path.is_file() else {}
    complete = manifest.get("complete", True) is not False
    unfinished: list[str] = []

    def part(rel: str, what: str) -> Any:
        """A stage's result; in a stopped run, None (and noted) where it did not finish."""
        summaries = manifest.get("summaries", {})
        if complete or rel in summaries:
            return read(rel, what)
        unfinished.append(what)
        return None

    try:
        attacks = [
            AttackResult.model_validate(found)
            for a in spec.attacks
            if (found := part(f"attacks/{a.label}/{RESULT}", f"attack {a.label}")) is not None
        ]
        if not attacks:
            raise ArtifactError(
                f"{out}: the run stopped before any attack finished; there is nothing to report "
                "yet: rerun the audit with --resume"
            )
        found = part(f"defense/{RESULT}", "defense") if spec.defense is not None else None
        defense = DefenseSummary.model_validate(found) if found is not None else None
        found = part("detection/result.json", "detection") if spec.detection is not None else None
        detection = DetectionResult.model_validate(found) if found is not None else None
        if not complete and not showcase:
            unfinished.append("showcase")
        return AuditResults(
            format="robustrl-results/1",  # RESULTS_FORMAT, as the field's Literal spells it
            verdict=Verdict.build(attacks, defense, spec.evaluation.threshold),
            victim=spec.victim.model_copy(update={"seat": manifest.get("victim_seat")}),
            baseline=Baseline.model_validate(
                read(f"{artifacts.get('baseline', 'baseline')}/{RESULT}", "baseline")
            ),
            attacks=attacks,
            defense=defense,
            saliency=showcase.get("saliency"),
            filmstrip=showcase.get("filmstrip"),
            manifest=Manifest.model_validate(manifest),
            detection=detection,
            unfinished=None if complete else unfinished,
        )
    except ValidationError as exc:
        raise ArtifactError(
            f"{out}: its results do not fit {RESULTS_FORMAT} ({first_problem(exc)}); they were "
            "written by an older robustrl: rerun the audit with --resume"
        ) from exc


#: Keys of results.json that hold timings or run-directory paths, not measurements.
NOT_MEASUREMENTS = frozenset(
    {
        "wall_s",
        "wall_time_ratio",
        "steps_per_s",
        "sps",
        "rollout_sps",
        "update_sps",
        "timing",
        "victims",
        "victim",
        "adversary",
        "adversaries",
    }
)


def measurements(results: AuditResults | dict[str, Any]) -> dict[str, Any]:
    """The measured numbers of ``results.json``: what two runs of one spec must agree on.

    Drops the manifest, timings and paths (which differ between run directories and machines).
    """
    if isinstance(results, AuditResults):
        results = results.model_dump(mode="json")

    def scrub(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: scrub(v) for k, v in value.items() if k not in NOT_MEASUREMENTS}
        if isinstance(value, list):
            return [scrub(v) for v in value]
        return value

    keep = ("verdict", "baseline", "attacks", "defense", "saliency", "detection")
    return scrub({k: results.get(k) for k in keep})
