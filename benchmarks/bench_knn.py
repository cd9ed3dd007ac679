"""IMAP's policy-coverage search: the full-row ``topk`` against the two-stage ``k_smallest``.

    python benchmarks/bench_knn.py

One rollout's scoring as the bonus does it (64 x 128 = 8,192 pong states of the adversary's 13
features against a 4,096-state cache, k = 10), in this process with one torch thread: the
search as it was (a fresh distance block per 512 queries, ``topk`` over each 4,096-wide row)
and as it is (:meth:`robustrl.attacks.imap.ParticleCoverage.score`: one reused buffer,
:func:`robustrl.attacks.imap.k_smallest`), alternated for ``--repeats`` rounds so that a slow
patch of the machine hits both. Prints the median milliseconds per rollout of each, their
ratio, and whether the two gave the same bits.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import torch

from robustrl.attacks.imap import ParticleCoverage


def full_topk_score(coverage: ParticleCoverage, x: torch.Tensor) -> torch.Tensor:
    """The search before the two-stage selection (commit d14f5ed), for the comparison."""
    reference = coverage.normalizer.forward(coverage.cache[: coverage.filled])
    k = min(coverage.k, len(reference))
    queries = coverage.normalizer.forward(x)
    ref_sq = reference.square().sum(-1)
    out = []
    for block in queries.split(512):
        d2 = torch.addmm(ref_sq, block, reference.T, alpha=-2.0)
        d2 += block.square().sum(-1, keepdim=True)
        nearest = d2.topk(k, dim=-1, largest=False, sorted=False).values
        out.append(torch.log1p(nearest.clamp_min(0.0).sqrt().mean(-1)))
    return torch.cat(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--rollout", type=int, default=64 * 128)
    parser.add_argument("--cache", type=int, default=4_096)
    parser.add_argument("--k", type=int, default=10)
    args = parser.parse_args()
    torch.set_num_threads(1)
    gen = torch.Generator().manual_seed(0)
    coverage = ParticleCoverage(13, args.k, args.cache, torch.Generator().manual_seed(1))
    past = torch.randn(args.rollout, 13, generator=gen) * torch.rand(13, generator=gen) * 3
    past[::4] = past[0]  # repeated states, as episode starts give
    coverage.normalizer.update(past)
    coverage.add(past)
    states = torch.randn(args.rollout, 13, generator=gen)
    print(f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())} on {os.cpu_count()} CPUs")
    times: dict[str, list[float]] = {"full topk": [], "two-stage": []}
    same = True
    for _ in range(args.repeats):
        began = time.perf_counter()
        before = full_topk_score(coverage, states)
        times["full topk"].append(time.perf_counter() - began)
        began = time.perf_counter()
        now = coverage.score(states)
        times["two-stage"].append(time.perf_counter() - began)
        same = same and torch.equal(before, now)
    medians = {name: statistics.median(t) * 1e3 for name, t in times.items()}
    for name, ms in medians.items():
        print(f"{name:10s} {ms:7.1f} ms per rollout of {args.rollout:,} states")
    print(f"speed-up: {medians['full topk'] / medians['two-stage']:.2f}x; same bits: {same}")


if __name__ == "__main__":
    main()
