"""Progress of one training run on stderr: a live rich bar on a terminal, plain log lines
elsewhere (and always in worker processes, which share one terminal)."""

from __future__ import annotations

import os
import sys
import time
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

#: Set in worker processes: training progress prints plain lines instead of live bars.
PLAIN_PROGRESS_ENV = "ROBUSTRL_PLAIN_PROGRESS"


class TrainingProgress:
    """Shows timesteps, steps/s and the current win rate of a training job.

    Use as a context manager and pass it as ``progress`` to ``PPOTrainer.train``.
    """

    def __init__(
        self, label: str, total: int, enabled: bool = True, log_every_s: float = 10.0
    ) -> None:
        self.label, self.total, self.enabled = label, total, enabled
        self.console = Console(stderr=True)
        # Worker processes share one terminal: they log lines instead of drawing bars.
        plain = bool(os.environ.get(PLAIN_PROGRESS_ENV))
        self.live = enabled and self.console.is_terminal and not plain
        self.log_every_s = log_every_s
        self._last_log = 0.0
        #: (monotonic time, timesteps) of the first iteration reported.
        self._start: tuple[float, int] | None = None
        self._progress: Progress | None = None
        self._task: Any = None

    def __enter__(self) -> TrainingProgress:
        if self.live:
            self._progress = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                TextColumn("{task.fields[info]}"),
                TimeElapsedColumn(),
                TimeRemainingColumn(),
                console=self.console,
            )
            self._progress.start()
            self._task = self._progress.add_task(self.label, total=self.total, info="")
        return self

    def __exit__(self, *exc: object) -> None:
        if self._progress is not None:
            self._progress.stop()

    def __call__(self, metrics: dict[str, Any], trainer: Any = None) -> None:
        """Report one iteration's metrics."""
        if not self.enabled:
            return
        done = int(metrics["timesteps"])
        now = time.monotonic()
        if self._start is None:  # a resumed job starts where its checkpoint was
            self._start = (now, done)
        win = _win(metrics)
        if self._progress is not None:
            info = f"{done:,} steps  {metrics['sps']:,}/s" + (f"  {win}" if win else "")
            self._progress.update(self._task, completed=done, info=info)
            return
        if now - self._last_log >= self.log_every_s or done >= self.total:
            self._last_log = now
            share = f" ({done / self.total:.0%})" if self.total > 0 else ""
            line = f"[{self.label}] {done:,} of {self.total:,} steps{share}  {metrics['sps']:,}/s"
            line += f"  {win}" if win else ""
            left = self._time_left(now, done)
            line += f"  {left}" if left else ""
            print(line, file=sys.stderr, flush=True)

    def _time_left(self, now: float, done: int) -> str:
        """The time to the end at this job's pace since it started here (evaluations
        included), once it has run a minute; empty before."""
        assert self._start is not None
        started, at_start = self._start
        elapsed, trained = now - started, done - at_start
        if elapsed < 60.0 or trained <= 0 or done >= self.total:
            return ""
        return f"about {_duration((self.total - done) * elapsed / trained)} left"


def _win(metrics: dict[str, Any]) -> str:
    """The iteration's win rate: the learning curve's evaluation where one ran, else the
    training episodes' (against the opponents trained on: mixes, curriculum stages)."""
    if metrics.get("eval_win_rate") is not None:
        return f"eval win {metrics['eval_win_rate']:.2f}"
    if metrics.get("win_rate") is not None:
        return f"training win {metrics['win_rate']:.2f}"
    return ""


def _duration(seconds: float) -> str:
    """``45 s``, ``12 min``, ``3.4 h``."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 90 * 60:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"
