"""A competing load for the real-time tests and benchmarks: ``per_core`` memory-hungry
busy processes per CPU (each writes over its own ``mb`` MB buffer without pause, so it
takes a whole core and thrashes the caches and the memory bus).

As a command (a person's way to load the machine while running the real-time tests)::

    .venv/bin/python -m tests.load --per-core 2 --mb 64 --seconds 600 &
    .venv/bin/python -m pytest tests/test_hil_realtime.py tests/test_realtime_stop.py -q -p no:randomly
    kill %1

In a test or benchmark: ``with busy_load(per_core=2): ...``.
"""

import argparse
import contextlib
import multiprocessing
import os
import signal
import time


def _hog(mb, seconds):
    """Write over ``mb`` MB, page by page, until ``seconds`` pass (or forever: 0)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    from host.realtime import end_with_parent

    if not end_with_parent(os.getppid()):  # a hog never outlives whoever started it
        return
    buf = bytearray(mb * 1024 * 1024)
    end = time.monotonic() + seconds if seconds else None
    v = 0
    while end is None or time.monotonic() < end:
        v = (v + 1) & 0xFF
        for i in range(0, len(buf), 4096):
            buf[i] = v
        buf[:] = bytes(len(buf)) if v == 0 else buf  # a full sweep of the buffer now and then


@contextlib.contextmanager
def busy_load(per_core=2, mb=64, seconds=0):
    """Start ``per_core`` hogs per CPU (see module docstring); stops them on exit."""
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_hog, args=(mb, seconds), daemon=True)
             for _ in range(per_core * (os.cpu_count() or 1))]
    for p in procs:
        p.start()
    try:
        time.sleep(0.3)  # let them allocate and reach full speed
        yield procs
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.join(5)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m tests.load", description=__doc__.split("\n\n")[0])
    ap.add_argument("--per-core", type=int, default=2, help="busy processes per CPU (default 2)")
    ap.add_argument("--mb", type=int, default=64, help="memory each one writes over [MB] (default 64)")
    ap.add_argument("--seconds", type=float, default=600.0, help="how long [s] (default 600)")
    a = ap.parse_args(argv)

    def _term(signum, frame):
        raise SystemExit(0)  # through the finally that stops the hogs

    signal.signal(signal.SIGTERM, _term)
    with busy_load(a.per_core, a.mb, a.seconds) as procs:
        print("load: %d busy processes of %d MB for %.0f s" % (len(procs), a.mb, a.seconds), flush=True)
        try:
            for p in procs:
                p.join()
        except KeyboardInterrupt:
            pass


if __name__ == "__main__":
    main()
