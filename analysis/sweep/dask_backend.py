"""Dask backend: the same run_chunk as the local pool, submitted to a
dask.distributed cluster (scheduler address "tcp://host:8786" or a Client)."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .chunk import ChunkResult, Job


class DaskBackend:
    """Chunks as Dask futures; results yielded as they complete."""

    def __init__(self, scheduler: Any, threads: int) -> None:
        """scheduler: an address string or a dask.distributed Client."""
        try:
            from dask.distributed import Client
        except ImportError as exc:
            from .options import SweepError
            raise SweepError("a scheduler was given but dask.distributed is not installed "
                             "(pip install 'dask[distributed]'): %s" % exc)
        self.threads = threads
        if isinstance(scheduler, Client):
            self.client = scheduler
            self._own = False
        elif isinstance(scheduler, str) and scheduler:
            try:
                self.client = Client(scheduler, timeout="10s")
            except (OSError, TimeoutError) as exc:
                from .options import SweepError
                raise SweepError("cannot reach the Dask scheduler at %r: %s" % (scheduler, exc))
            self._own = True
        else:
            from .options import SweepError
            raise SweepError("scheduler must be an address string or a dask Client, got %r" % (scheduler,))

    def run(self, jobs: Iterable[Job]) -> Iterator[tuple[int, ChunkResult]]:
        from dask.distributed import as_completed
        from .chunk import run_chunk
        futs = {}
        for idx, T, dz, opts in jobs:
            f = self.client.submit(run_chunk, T, dz, opts, self.threads, pure=False,
                                   key="robbit-sweep-chunk-%d-%s" % (idx, id(self)))
            futs[f] = idx
        try:
            for f in as_completed(list(futs)):
                yield futs[f], f.result()
        finally:
            for f in futs:
                if not f.done():
                    f.cancel()

    def close(self) -> None:
        if self._own:
            self.client.close()
