"""Executors: the same results in the same order inline and on a process pool; errors surface."""

from __future__ import annotations

import time

import pytest

from robustrl.audit.executors import Job, run_jobs
from robustrl.errors import RobustRLError
from robustrl.specs import ExecutorSpec


def square_with_threads(x: int) -> tuple[int, int]:
    import torch

    return x * x, torch.get_num_threads()


def fail_on(x: int, bad: int) -> int:
    if x == bad:
        raise RobustRLError(f"job {x} failed on purpose")
    return x


def test_pool_and_inline_give_the_same_results_in_order():
    jobs = [Job(f"square {x}", square_with_threads, {"x": x}) for x in range(5)]
    inline = run_jobs(jobs, ExecutorSpec(workers=1), log=lambda _: None)
    logged: list[str] = []
    pooled = run_jobs(jobs, ExecutorSpec(workers=2), log=logged.append)
    assert [r[0] for r in inline] == [r[0] for r in pooled] == [0, 1, 4, 9, 16]
    assert all(threads == 1 for _, threads in pooled)  # one torch thread per worker
    assert sorted(line.split(" (")[0] for line in logged) == [f"done  square {x}" for x in range(5)]
    # Each line counts the jobs finished so far, whichever finished first.
    counts = [line.rsplit("), ", 1)[1] for line in logged]
    assert counts == [f"{k} of 5 finished" for k in range(1, 6)]


def sleep_for(seconds: float) -> tuple[float, float]:
    start = time.time()
    time.sleep(seconds)
    return start, time.time()


@pytest.mark.parametrize("workers", [1, 2])
def test_a_job_starts_only_after_the_jobs_it_waits_for(workers):
    jobs = [
        Job("first", sleep_for, {"seconds": 0.6}),
        Job("beside", sleep_for, {"seconds": 0.3}),
        Job("second", sleep_for, {"seconds": 0.1}, after=(0,)),
        Job("last", sleep_for, {"seconds": 0.1}, after=(1, 2)),
    ]
    first, beside, second, last = run_jobs(jobs, ExecutorSpec(workers=workers), log=print)
    assert second[0] >= first[1]
    assert last[0] >= max(beside[1], second[1])
    if workers == 2:  # the job that waits for nothing runs beside the chain
        assert beside[0] < first[1]


def test_waiting_for_a_later_job_is_refused():
    jobs = [Job("a", sleep_for, {"seconds": 0}, after=(1,)), Job("b", sleep_for, {"seconds": 0})]
    with pytest.raises(ValueError, match="waits for"):
        run_jobs(jobs, ExecutorSpec(workers=2), log=print)


def test_a_failing_job_raises_its_error():
    jobs = [Job(f"job {x}", fail_on, {"x": x, "bad": 2}) for x in range(4)]
    with pytest.raises(RobustRLError, match="job 2 failed on purpose"):
        run_jobs(jobs, ExecutorSpec(workers=2), log=lambda _: None)
    with pytest.raises(RobustRLError, match="job 2 failed on purpose"):
        run_jobs(jobs, ExecutorSpec(workers=1), log=lambda _: None)


def test_ray_without_ray_installed_is_a_clear_error(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray":
            raise ImportError("no ray")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(RobustRLError, match="pip install"):
        run_jobs([Job("x", fail_on, {"x": 0, "bad": 1})], ExecutorSpec(kind="ray"))
