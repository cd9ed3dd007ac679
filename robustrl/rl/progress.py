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
        win = metrics.get("eval_win_rate", metrics.get("win_rate"))
        info = f"{metrics['timesteps']:,} steps  {metrics['sps']:,}/s"
        if win is not None:
            info += f"  win {win:.2f}"
        if self._progress is not None:
            self._progress.update(self._task, completed=metrics["timesteps"], info=info)
            return
        now = time.monotonic()
        if now - self._last_log >= self.log_every_s or metrics["timesteps"] >= self.total:
            self._last_log = now
            print(f"[{self.label}] {info}", file=sys.stderr, flush=True)
