"""Work split over the cores: numpy's loops and scipy's sparse kernels release the GIL,
so plain threads run them side by side. The simulation's large passes (spring geometry,
spring blocks, placing them in the matrix, CG's products) are memory bound and gain
from a second core."""
from __future__ import annotations

import os

PARALLEL_MIN_ITEMS = 20_000      # in_parts splits work from this many items (springs, blocks)
MAX_THREADS = 4

_POOLS: dict = {}


def threads() -> int:
    """The cores this process may run on (taskset, a container's CPU set), at most MAX_THREADS."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return min(cores or 1, MAX_THREADS)


def pool(workers: int):
    """A pool of workers - 1 threads (the caller's thread is the last worker)."""
    from concurrent.futures import ThreadPoolExecutor
    if workers not in _POOLS:
        _POOLS[workers] = ThreadPoolExecutor(workers - 1, thread_name_prefix="foamsim")
    return _POOLS[workers]


def in_parts(fn, m: int, min_items: int | None = None) -> None:
    """fn(slice) over [0, m), in one part per core from ``min_items`` items on (default
    PARALLEL_MIN_ITEMS)."""
    k = threads()
    if k < 2 or m < (PARALLEL_MIN_ITEMS if min_items is None else min_items):
        fn(slice(0, m))
        return
    cuts = [m * q // k for q in range(k + 1)]
    parts = [slice(a, b) for a, b in zip(cuts, cuts[1:])]
    futures = [pool(k).submit(fn, sl) for sl in parts[1:]]
    fn(parts[0])
    for f in futures:
        f.result()
