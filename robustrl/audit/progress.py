"""The live table of a stage's jobs on a terminal, read from the jobs' metrics files."""

from __future__ import annotations

import os
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.console import Console

from robustrl.errors import ArtifactError
from robustrl.rl.progress import PLAIN_PROGRESS_ENV
from robustrl.storage import open_regular, try_parse_json


@dataclass
class WatchedJob:
    """A job whose training the stage display follows through its ``metrics.jsonl`` files."""

    label: str
    folder: Path
    total: int


def _last_line(path: Path) -> dict[str, Any] | None:
    """The last complete JSON line of a metrics file (it may be mid-write)."""
    try:
        with open_regular(path, "metrics file") as handle:  # never blocks on a named pipe
            handle.seek(0, os.SEEK_END)
            size = handle.tell()
            handle.seek(max(0, size - 4096))
            lines = handle.read().splitlines()
    except (OSError, ArtifactError):
        return None
    for raw in reversed(lines):
        value = try_parse_json(raw)
        if isinstance(value, dict):
            return value
    return None


def job_status(job: WatchedJob) -> dict[str, Any]:
    """Timesteps so far (over all of the job's training runs), latest steps/s and win rate."""
    done, sps, win, newest = 0, None, None, -1.0
    for path in job.folder.rglob("metrics.jsonl"):
        line = _last_line(path)
        if line is None:
            continue
        done += int(line.get("timesteps", 0))
        mtime = path.stat().st_mtime
        if mtime > newest:
            newest = mtime
            sps = line.get("sps")
            win = line.get("eval_win_rate", line.get("win_rate"))
    return {"timesteps": min(done, job.total), "sps": sps, "win_rate": win}


class StageDisplay:
    """A live table of one stage's jobs on a terminal: timesteps, steps/s, win rate, ETA.

    Off a terminal it shows nothing (jobs print their own log lines). ``finished`` marks
    jobs as done; the table refreshes from the jobs' metrics files twice a second.
    """

    def __init__(self, stage: str, jobs: list[WatchedJob], enabled: bool = True) -> None:
        self.stage, self.jobs = stage, jobs
        self.console = Console(stderr=True)
        self.live_enabled = (
            enabled and self.console.is_terminal and not os.environ.get(PLAIN_PROGRESS_ENV)
        )
        self.done: dict[str, str] = {}
        self._live: Any = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def live(self) -> bool:
        """True when the table is drawn (jobs should then keep quiet)."""
        return self.live_enabled

    def finished(self, label: str, note: str = "done") -> None:
        """Mark a job as finished."""
        self.done[label] = note

    def _table(self) -> Any:
        from rich.table import Table

        table = Table(title=f"stage {self.stage}", expand=False)
        for name in ("job", "timesteps", "steps/s", "win rate", "ETA"):
            table.add_column(name, justify="left" if name == "job" else "right")
        for job in self.jobs:
            if job.label in self.done:
                table.add_row(job.label, f"{job.total:,}", "", "", self.done[job.label])
                continue
            status = job_status(job)
            sps, win = status["sps"], status["win_rate"]
            left = job.total - status["timesteps"]
            eta = f"{left / sps:,.0f} s" if sps and status["timesteps"] else "-"
            table.add_row(
                job.label,
                f"{status['timesteps']:,} / {job.total:,}",
                f"{sps:,}" if sps else "-",
                f"{win:.2f}" if win is not None else "-",
                eta,
            )
        return table

    def _refresh(self) -> None:
        while not self._stop.wait(0.5):
            self._live.update(self._table())

    def __enter__(self) -> StageDisplay:
        if self.live_enabled and self.jobs:
            from rich.live import Live

            self._live = Live(self._table(), console=self.console, refresh_per_second=2)
            self._live.start()
            self._thread = threading.Thread(target=self._refresh, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._live is not None:
            self._stop.set()
            if self._thread is not None:
                self._thread.join()
            self._live.update(self._table())
            self._live.stop()
