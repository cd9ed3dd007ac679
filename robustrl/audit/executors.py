"""Where independent jobs run: in this process, on a local process pool, or as Ray tasks.

A job is a module-level function and its keyword arguments, so it pickles to a worker process or
a Ray node. Jobs write their artifacts themselves (atomically, in folders keyed by content), so
the executor only schedules them and collects their return values in submission order. A job
may name jobs that must finish before it starts (``after``): the executor starts each job as soon
as those are done, so a long chain of steps shares the cores with its neighbours. Every
worker uses one torch thread: on small networks a second thread costs more than it gives, and
``workers`` processes already use the cores.
"""

from __future__ import annotations

import atexit
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from robustrl.audit import activity
from robustrl.audit.jobs import JobFolder
from robustrl.errors import RobustRLError
from robustrl.rl.progress import PLAIN_PROGRESS_ENV
from robustrl.specs import ExecutorSpec


@dataclass
class Job:
    """One unit of work: ``fn(**kwargs)``, shown as ``label``.

    ``folder`` (optional) is the job's folder: a stage skips a job whose folder holds a
    finished, verified result (:mod:`robustrl.jobs`). ``after`` holds the indices (in the list
    given to :func:`run_jobs`) of earlier jobs that must finish before this one starts.
    ``watch`` (optional) is the folder whose metrics files show the job's progress, where its
    training does not run in ``folder`` (a defense job's rounds); ``folder``'s by default.
    ``model`` (optional) is what the job's result is: a finished result in ``folder`` that does
    not fit it is rerun (:func:`~robustrl.audit.jobs.fitting`).
    """

    label: str
    fn: Callable[..., Any]
    kwargs: dict[str, Any] = field(default_factory=dict)
    cpus: int = 1
    folder: JobFolder | None = None
    after: tuple[int, ...] = ()
    watch: Path | None = None
    model: type[BaseModel] | None = None


#: Seconds between a worker's checks that the process that started it is still alive.
WATCHDOG_PERIOD_S = 0.5


def _die_with_parent(parent: int) -> None:
    """End this worker when ``parent`` (the run's main process) ends, however it ends.

    Linux delivers SIGKILL at once through the parent-death signal; everywhere a watchdog
    thread notices the parent is gone within :data:`WATCHDOG_PERIOD_S` (a killed parent
    re-parents its children), so no worker outlives its run to keep training beside a resume.
    """
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):  # pragma: no cover - exotic libc
            pass
    if os.getppid() != parent:
        os._exit(70)

    def watch() -> None:
        while True:
            time.sleep(WATCHDOG_PERIOD_S)
            if os.getppid() != parent:
                os._exit(70)

    threading.Thread(target=watch, name="robustrl-parent-watchdog", daemon=True).start()


def one_torch_thread() -> None:
    """Jobs use one torch thread: on these small networks a second thread costs more than it
    gives, and one thread keeps results bitwise reproducible. Every process that runs jobs (the
    main process, each worker) calls this once."""
    import torch

    torch.set_num_threads(1)


#: Set in workers: how many threads one job may use (MuJoCo's batch stepping reads it).
JOB_THREADS_ENV = "ROBUSTRL_JOB_THREADS"


def _init_worker(parent: int | None = None) -> None:
    # One job per core: numerical libraries in the worker must not start a thread per core.
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", JOB_THREADS_ENV):
        os.environ.setdefault(name, "1")
    one_torch_thread()
    os.environ[PLAIN_PROGRESS_ENV] = "1"
    if parent is not None:
        # Ctrl-C reaches the whole process group: the main process handles it and stops us.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        _die_with_parent(parent)


def _timed(fn: Callable[..., Any], kwargs: dict[str, Any]) -> tuple[Any, float]:
    start = time.perf_counter()
    out = fn(**kwargs)
    return out, time.perf_counter() - start


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def default_workers() -> int:
    """The number of CPU cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


Done = Callable[[int, float], None]


def run_jobs(
    jobs: Sequence[Job],
    executor: ExecutorSpec | None = None,
    log: Callable[[str], None] = _log,
    on_done: Done | None = None,
) -> list[Any]:
    """Run ``jobs`` where ``executor`` says; their results in the order given.

    ``on_done(index, wall_s)`` is called as each job finishes. The first failing job stops the
    rest (finished ones keep their artifacts) and its error is raised here. A job starts only
    once the jobs in its ``after`` have finished; those must come before it in ``jobs``.
    """
    executor = executor or ExecutorSpec()
    if not jobs:
        return []
    for i, job in enumerate(jobs):
        if any(not 0 <= j < i for j in job.after):
            raise ValueError(f"{job.label}: waits for {job.after}, not all earlier jobs")

    finished = 0

    def done(i: int, wall: float, where: str = "") -> None:
        nonlocal finished
        finished += 1
        log(f"done  {jobs[i].label} ({wall:.1f} s{where}), {finished} of {len(jobs)} finished")
        if on_done is not None:
            on_done(i, wall)

    if executor.kind == "ray":
        return _run_ray(jobs, executor, done)
    workers = min(executor.workers or default_workers(), len(jobs))
    if workers <= 1:
        results = []
        for i, job in enumerate(jobs):
            activity.set_running([job.label])
            out, wall = _timed(job.fn, job.kwargs)
            done(i, wall)
            results.append(out)
        activity.set_running([])
        return results
    return _run_pool(jobs, workers, done)


#: The worker pool, kept from stage to stage: starting a worker (a Python with torch) costs
#: seconds, and an audit runs several stages.
_POOL: dict[str, Any] = {"pool": None, "workers": 0}


def _shared_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of at least ``workers`` processes, reused when one is already running."""
    pool = _POOL["pool"]
    if pool is not None and _POOL["workers"] >= workers and not getattr(pool, "_broken", False):
        return pool
    shutdown_pool()
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=get_context("spawn"),
        initializer=_init_worker,
        initargs=(os.getpid(),),
    )
    _POOL.update(pool=pool, workers=workers)
    return pool


def shutdown_pool() -> None:
    """Stop the shared worker pool (its workers are idle between stages)."""
    pool = _POOL["pool"]
    _POOL.update(pool=None, workers=0)
    if pool is not None:
        pool.shutdown(wait=True)


atexit.register(shutdown_pool)


def _run_pool(jobs: Sequence[Job], workers: int, done_cb: Callable[..., None]) -> list[Any]:
    results: list[Any] = [None] * len(jobs)
    waiting = {i: set(job.after) for i, job in enumerate(jobs)}
    pool = _shared_pool(workers)
    futures: dict[Future[Any], int] = {}
    pending: set[Future[Any]] = set()

    def submit_ready() -> None:
        # In list order: the pool starts queued jobs first come, first served.
        for i in [i for i, deps in waiting.items() if not deps]:
            del waiting[i]
            future = pool.submit(_timed, jobs[i].fn, jobs[i].kwargs)
            futures[future] = i
            pending.add(future)

    try:
        submit_ready()
        while pending:
            activity.set_running([jobs[futures[f]].label for f in pending if f.running()])
            done, _ = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
            for future in done:
                pending.discard(future)
                i = futures[future]
                error = future.exception()
                if error is not None:
                    raise error
                results[i], wall = future.result()
                done_cb(i, wall)
                for deps in waiting.values():
                    deps.discard(i)
            submit_ready()
    except BaseException:
        _POOL.update(pool=None, workers=0)
        _stop(pool)  # what was running stays recorded for the interrupt's message
        raise
    activity.set_running([])
    return results


def _stop(pool: ProcessPoolExecutor) -> None:
    """Stop every worker now (a failed job or an interrupt): their checkpoints stay on disk.

    ``shutdown`` alone would wait for the running jobs to finish, possibly for hours.
    """
    processes = list(getattr(pool, "_processes", {}).values())
    for process in processes:
        if process.is_alive():
            process.kill()
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.join(timeout=5)


def _run_ray(
    jobs: Sequence[Job], executor: ExecutorSpec, done_cb: Callable[..., None]
) -> list[Any]:
    try:
        import ray
    except ImportError as exc:
        raise RobustRLError(
            "executor kind 'ray' needs Ray: pip install 'robustrl[ray]' (or pip install ray)"
        ) from exc
    if not ray.is_initialized():
        # One Ray per process, kept for every stage (starting one costs many seconds) and
        # shut down when the process ends.
        options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": True}
        if executor.address is not None:
            options["address"] = executor.address
        else:
            options["num_cpus"] = executor.workers or default_workers()
        ray.init(**options)
        atexit.register(ray.shutdown)
    try:
        cluster = float(ray.cluster_resources().get("CPU", 0))
        wanted = max(max(job.cpus, executor.cpus_per_job) for job in jobs)
        if wanted > cluster:
            raise RobustRLError(
                f"executor.cpus_per_job: a job asks for {wanted} CPUs but the Ray cluster has "
                f"{cluster:g}; it would wait forever. Lower cpus_per_job or add nodes"
            )
        remote = ray.remote(_ray_job)
        refs: list[Any] = []
        for job in jobs:
            # Ray starts a task once the objects among its arguments exist: the jobs it waits for.
            refs.append(
                remote.options(num_cpus=max(job.cpus, executor.cpus_per_job)).remote(
                    job.fn, job.kwargs, *[refs[j] for j in job.after]
                )
            )
        index = {ref: i for i, ref in enumerate(refs)}
        results: list[Any] = [None] * len(jobs)
        pending = list(refs)
        activity.set_running([job.label for job in jobs])
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            i = index[ready[0]]
            try:
                results[i], wall = ray.get(ready[0])
            except ray.exceptions.RayTaskError as exc:
                for ref in pending:
                    ray.cancel(ref)
                cause = exc.cause if isinstance(exc.cause, BaseException) else exc
                raise cause from None
            done_cb(i, wall, ", ray")
        activity.set_running([])
        return results
    except BaseException:
        ray.shutdown()  # a fresh Ray for the next run: cancelled tasks may still hold workers
        raise


def _ray_job(fn: Callable[..., Any], kwargs: dict[str, Any], *after: Any) -> tuple[Any, float]:
    del after  # the results of the jobs this one waited for: only their completion matters
    import ray

    from robustrl.audit.jobs import RAY_NODE

    RAY_NODE["id"] = ray.get_runtime_context().get_node_id()
    _init_worker()
    return _timed(fn, kwargs)
