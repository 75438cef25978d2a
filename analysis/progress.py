"""Progress of a long computation on stderr: tqdm's bar on a terminal, plain lines in a
pipe or a log file (no carriage returns), one helper for `robbit sweep`, `fixed-points`,
`stability` and `figures`."""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable, Iterator
from typing import Any, Protocol


class Progress(Protocol):
    """What a progress bar offers its computation (tqdm's bar and PlainProgress)."""

    def update(self, n: int = 1) -> Any: ...

    def close(self) -> None: ...


def bar(total: int, desc: str, unit: str, enabled: bool = True, initial: int = 0, tqdm_unit: str | None = None,
        every_s: float = 5.0) -> Progress | None:
    """An object with ``update(k)`` and ``close()`` counting ``total`` items of ``unit``
    (plural, for the plain lines; ``tqdm_unit``, default ``unit``, for the bar), or None
    when not ``enabled``. The plain line: ``desc: n / total unit (p %), t s``, at most one
    every ``every_s`` seconds and always the last."""
    if not enabled:
        return None
    if not sys.stderr.isatty():
        return PlainProgress(total, desc, unit, initial, every_s)
    from tqdm import tqdm
    return tqdm(total=total, initial=initial, unit=tqdm_unit or unit, file=sys.stderr, desc=desc,
                dynamic_ncols=True)


class PlainProgress:
    """tqdm's update/close for a pipe: one line at most every ``every_s`` [s] and at the end."""

    def __init__(self, total: int, desc: str, unit: str, initial: int = 0, every_s: float = 5.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.total, self.desc, self.unit, self.n, self.every_s, self._time = total, desc, unit, initial, every_s, clock
        self._t0 = self._last = self._time()

    def update(self, k: int = 1) -> None:
        self.n += k
        now = self._time()
        if now - self._last >= self.every_s or self.n >= self.total:
            self._last = now
            sys.stderr.write("%s: %d / %d %s (%.0f %%), %.0f s\n" % (
                self.desc, self.n, self.total, self.unit, 100.0 * self.n / max(self.total, 1), now - self._t0))
            sys.stderr.flush()

    def close(self) -> None:
        pass


def chunk_size(n_items: int, multiple: int = 1, steps: int = 30) -> int:
    """Items per call when a computation is cut up for its progress: about ``steps``
    calls, a whole number of ``multiple`` (e.g. numba's thread count) per call."""
    per_step = -(-n_items // steps)
    return max(multiple, -(-per_step // multiple) * multiple)


@contextlib.contextmanager
def one_iteration_at_a_time() -> Iterator[None]:
    """numba's prange hands out one iteration at a time (a dynamic schedule) inside: in
    a computation cut into calls, a thread slowed by a neighbour's job then takes fewer
    items, and each call's end waits for at most one item instead of a static share.
    The order in which items run does not change any item's bits."""
    import numba

    before = numba.get_parallel_chunksize()
    numba.set_parallel_chunksize(1)
    try:
        yield
    finally:
        numba.set_parallel_chunksize(before)
