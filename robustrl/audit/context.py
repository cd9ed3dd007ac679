"""One audit run: the spec, its opened run directory, and the stage runner every stage uses.

A stage is a list of :class:`~robustrl.audit.executors.Job`, each with its content-keyed
folder. :meth:`RunContext.run_stage` reuses the finished, verified ones, repairs and reruns the
damaged ones, runs the rest on the spec's executor (local processes or Ray) with a live table on
terminals, and records the stage's timing for the manifest.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from robustrl.audit import activity
from robustrl.audit.executors import Job, run_jobs
from robustrl.audit.jobs import Inspection, JobFolder, fitting
from robustrl.specs import AuditSpec
from robustrl.storage import inside, write_json

Log = Callable[[str], None]


def log_to_stderr(message: str) -> None:
    """The default log: one line on stderr."""
    print(message, file=sys.stderr, flush=True)


@dataclass
class Stage:
    """Timing of one stage: how many jobs ran and how many were reused from disk."""

    name: str
    jobs: int = 0
    reused: int = 0
    wall_s: float = 0.0


@dataclass
class RunContext:
    """One audit run: the spec, its (opened, locked) run directory ``out``, and how it runs."""

    spec: AuditSpec
    out: Path
    progress: bool = True
    log: Log = log_to_stderr
    stages: list[Stage] = field(default_factory=list)
    #: Folders (relative to ``out``) of the single-job stages, recorded in the manifest.
    artifacts: dict[str, str] = field(default_factory=dict)
    #: sha256 of the stage summaries written by this process, recorded in the manifest.
    summaries: dict[str, str] = field(default_factory=dict)

    def job(self, rel: str, key: str, what: str, uses: tuple[str, ...] = ()) -> JobFolder:
        """The folder ``rel`` of the run directory for the job ``key`` (whose result relies on
        the finished jobs in the folders ``uses``: :attr:`JobFolder.uses`)."""
        return JobFolder(self.out, rel, key, what, uses)

    def write_summary(self, rel: str, data: Any) -> None:
        """A stage summary (``attacks/LABEL/result.json``), its digest kept for the manifest."""
        self.summaries[rel] = write_json(inside(self.out, rel), data)

    def run_stage(self, name: str, jobs: list[Job], totals: list[int] | None = None) -> list[Any]:
        """Run one stage's jobs; returns their results (JSON-ready dicts) in order.

        A finished job whose files verify (and whose result fits the job's ``model``, where it
        has one) is reused without running; one whose files fail verification is logged,
        repaired (the bad files moved aside) and run again from its last checkpoint. With
        ``totals`` (timesteps per job) a terminal shows a live table of the jobs, read from
        their metrics files, and the jobs' own progress lines are silenced.
        """
        from robustrl.audit.progress import StageDisplay, WatchedJob

        activity.set_stage(name)
        stage = Stage(name, len(jobs))
        # Jobs may share a folder (a step run ahead of the job it belongs to): each folder is
        # inspected and repaired once.
        inspected: dict[str, Inspection] = {}
        # Steps run ahead of a job share its folder; the folder's result is the job's.
        models = {j.folder.rel: j.model for j in jobs if j.folder is not None and j.model}
        for job in jobs:
            if job.folder is not None and job.folder.rel not in inspected:
                model = models.get(job.folder.rel)
                inspected[job.folder.rel] = fitting(job.folder.inspect(), job.folder, model)
        found = [inspected[j.folder.rel] if j.folder else Inspection("new") for j in jobs]
        reused = [f.state == "done" for f in found]
        stage.reused = sum(reused)
        for job, inspection in zip(jobs, found, strict=True):
            if inspection.state == "done":
                self.log(f"reuse {job.label} (finished earlier, verified)")
        for rel, inspection in inspected.items():
            if inspection.state != "done":
                next(j.folder for j in jobs if j.folder and j.folder.rel == rel).repair(
                    inspection, self.log
                )
        self.log(f"stage {name}: {len(jobs)} jobs, {stage.reused} finished earlier")
        watched = [
            WatchedJob(job.label, job.watch or job.folder.path, total)
            for job, total in zip(jobs, totals or [0] * len(jobs), strict=True)
            if total > 0 and job.folder is not None
        ]
        start = time.perf_counter()
        results: list[Any] = [f.result for f in found]
        todo = [i for i, again in enumerate(reused) if not again]
        with StageDisplay(name, watched, enabled=self.progress and bool(totals)) as display:
            if display.live:  # the table shows progress: the jobs keep quiet
                jobs = [
                    replace(j, kwargs={**j.kwargs, "progress": False})
                    if "progress" in j.kwargs
                    else j
                    for j in jobs
                ]
            for job, again in zip(jobs, reused, strict=True):
                if again:
                    display.finished(job.label, "reused")

            def finished(k: int, wall: float) -> None:
                display.finished(jobs[todo[k]].label, f"done in {wall:,.0f} s")

            ran = run_jobs(_pending(jobs, todo), self.spec.executor, self.log, on_done=finished)
        for i, value in zip(todo, ran, strict=True):
            results[i] = value
        stage.wall_s = round(time.perf_counter() - start, 2)
        self.stages.append(stage)
        activity.set_stage(None)
        return results


def _pending(jobs: list[Job], todo: list[int]) -> list[Job]:
    """The jobs at ``todo``, each waiting only for the jobs among them (reused ones are done)."""
    position = {i: k for k, i in enumerate(todo)}
    return [
        replace(jobs[i], after=tuple(position[j] for j in jobs[i].after if j in position))
        for i in todo
    ]
