"""Work that holds the GIL, spread over the cores in worker processes.

Threads do not help a C routine that keeps the GIL for its whole run (skimage's watershed):
`map_in_processes` hands independent pieces of such work to worker processes, one per
further core, and works on pieces itself meanwhile, so that a run gains a core without
waiting for the workers to start. The workers are started once per process (forkserver,
or spawn where there is none: never a fork of this process, whose other threads may hold
locks) and reused. The results do not depend on how many cores there are.

Worker processes start only after `allow_processes()`, which the command line calls: a
started worker imports the main module of the program again, which only a script guarded
by `if __name__ == "__main__"` survives, and inside QGIS it would start QGIS. Elsewhere
(the API, tests, dask workers) the work stays in this process.
"""

from __future__ import annotations

import multiprocessing
import os
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, wait
from typing import Any, TypeVar

T = TypeVar("T")

_IN_FLIGHT_PER_WORKER = 2
"""Pieces queued per worker: enough to keep it busy, few enough that the pieces' arrays,
pickled on their way, stay a small share of memory."""

_pool: ProcessPoolExecutor | None = None
_allowed = False


def allow_processes() -> None:
    """Let `map_in_processes` start worker processes (for a program whose main module is
    guarded, as the command line's is)."""
    global _allowed
    _allowed = True


def worker_count() -> int:
    """Worker processes to use besides this one: one per further core once allowed; none in
    a daemonic process (a dask worker: it may not start processes, and its siblings hold the
    cores)."""
    if not _allowed or multiprocessing.current_process().daemon:
        return 0
    return max(0, (os.cpu_count() or 1) - 1)


def _workers(count: int) -> ProcessPoolExecutor:
    global _pool
    if _pool is None:
        methods = multiprocessing.get_all_start_methods()
        context = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
        _pool = ProcessPoolExecutor(max_workers=count, mp_context=context)
    return _pool


def map_in_processes(function: Callable[..., T], jobs: Sequence[tuple[Any, ...]]) -> list[T]:
    """[function(*job) for job in jobs], the jobs shared between this process and the
    worker processes. `function` must be importable by name (a module's function) and its
    arguments and results picklable; results come back in the order of `jobs`."""
    count = worker_count()
    if count == 0 or len(jobs) < 2:
        return [function(*job) for job in jobs]
    pool = _workers(count)
    results: list[Any] = [None] * len(jobs)
    pending = deque(range(len(jobs)))
    running: dict[Future, int] = {}
    while pending or running:
        while len(pending) > 1 and len(running) < _IN_FLIGHT_PER_WORKER * count:
            index = pending.popleft()
            running[pool.submit(function, *jobs[index])] = index
        if pending:  # this process takes the pieces from the other end meanwhile
            index = pending.pop()
            results[index] = function(*jobs[index])
            finished = [future for future in running if future.done()]
        else:
            finished = list(wait(running).done)
        for future in finished:
            results[running.pop(future)] = future.result()
    return results
