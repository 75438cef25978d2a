"""Where the chunks run: in-process, a local process pool, or a Dask cluster
(``dask_backend``); all run the same ``chunk.run_chunk``."""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor, FIRST_COMPLETED, wait
from typing import Any, Protocol

from .chunk import ChunkResult, Job, _warm, run_chunk
from .options import SweepError

# Measured on the 2-core box (benchmarks/bench_sweep.py --layouts, README
# there): one process x 2 numba threads beat 2 processes x 1 thread (4.9-5.7 s
# against 6.0-7.9 s for 900 x 20 s), so the default is one worker process using
# every core through numba.
DEFAULT_WORKERS = 1
DEFAULT_THREADS = 2


class Backend(Protocol):
    """Where a sweep's chunks run: results come back as they finish, in any order."""

    def run(self, jobs: Iterable[Job]) -> Iterator[tuple[int, ChunkResult]]: ...

    def close(self) -> None: ...
class _Local:
    """In-process backend (workers=0): no pickling, handy for tests and debugging."""

    def __init__(self, threads: int) -> None:
        self.threads = threads

    def run(self, jobs: Iterable[Job]) -> Iterator[tuple[int, ChunkResult]]:
        for idx, T, dz, opts in jobs:
            yield idx, run_chunk(T, dz, opts, self.threads)

    def close(self) -> None:
        pass


class _Pool:
    """Local process pool (spawn: numba's thread pool is not fork-safe)."""

    def __init__(self, workers: int, threads: int) -> None:
        import multiprocessing
        self.threads = threads
        self.ex = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                      initializer=_warm, initargs=(threads,))

    def run(self, jobs: Iterable[Job]) -> Iterator[tuple[int, ChunkResult]]:
        pending: dict[Future[ChunkResult], int] = {self.ex.submit(run_chunk, T, dz, opts, self.threads): idx for idx, T, dz, opts in jobs}
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    idx = pending.pop(f)
                    yield idx, f.result()
        finally:
            for f in pending:
                f.cancel()

    def close(self) -> None:
        self.ex.shutdown(wait=True, cancel_futures=True)


def default_threads(workers: int, scheduler: Any = None) -> int:
    """Numba threads per worker when not given: the local cores shared among the
    local workers (no oversubscription); 1 per Dask task, since a Dask cluster
    already runs one task per worker thread."""
    if scheduler is not None:
        return 1
    cores = os.cpu_count() or DEFAULT_THREADS
    return max(1, cores // max(1, workers))


def make_backend(workers: int | None = None, threads: int | None = None, scheduler: Any = None) -> Backend:
    """Backend for run_sweep: Dask when scheduler (address or Client) is given,
    in-process for workers == 0, else a local process pool."""
    workers = DEFAULT_WORKERS if workers is None else workers
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
        raise SweepError("workers must be an int >= 0 (0 = in-process), got %r" % (workers,))
    threads = default_threads(workers, scheduler) if threads is None else threads
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise SweepError("threads per worker must be an int >= 1, got %r" % (threads,))
    if scheduler is not None:
        from .dask_backend import DaskBackend
        return DaskBackend(scheduler, threads)
    if workers == 0:
        return _Local(threads)
    return _Pool(workers, threads)


def _backend_name(workers, threads, scheduler):
    w = DEFAULT_WORKERS if workers is None else workers
    t = default_threads(w, scheduler) if threads is None else threads
    if scheduler is not None:
        return "dask(%s) x %d numba threads" % (scheduler if isinstance(scheduler, str) else "client", t)
    return "in-process x %d numba threads" % t if w == 0 else "%d processes x %d numba threads" % (w, t)
