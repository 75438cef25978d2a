"""Benchmark: what cutting the fixed-point grid and the stability classification into
chunks (for `robbit fixed-points` / `stability`'s progress) costs against one call.

Run: .venv/bin/python benchmarks/bench_progress_chunks.py [--grid 150] [--repeat 3]
Interleaved rounds in one process: the grid with every energy row in one call (the
code's shape before the cut) and with the default chunks, then the classification of
the unstable points in one call and in the default chunks; median wall time of each and
the ratio chunked (with the progress lines on stderr) / one call, of the medians and per
round (the rounds pair the two back to back, so slow phases of a shared machine cancel),
and of the process's CPU time (all threads: what the cut itself costs, apart from waiting
for a CPU that a neighbour's job holds). Checks the outputs are the same bits. Writes
benchmarks/results/progress_chunks.json. Not part of the test suite.
"""
import argparse
import json
import os
import resource
import statistics
import sys
import time

import numba

from analysis import fixed_points, stability
from analysis.progress import chunk_size

RESULTS_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")


def _cpu_s():
    r = resource.getrusage(resource.RUSAGE_SELF)  # every thread of the process
    return r.ru_utime + r.ru_stime


def _timed(fn, cpu):
    t0, c0 = time.perf_counter(), _cpu_s()
    out = fn()
    cpu.append(_cpu_s() - c0)
    return time.perf_counter() - t0, out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", type=int, default=150, help="points per axis (150, the command's default)")
    ap.add_argument("--repeat", type=int, default=3, help="interleaved rounds")
    ap.add_argument("--cycles", type=int, default=150, help="cycles per unstable point (150, the default)")
    ap.add_argument("--no-classify", action="store_true", help="time the grid only")
    a = ap.parse_args(argv)

    fixed_points.fixed_point_grid(4, 4)  # numba's cache loaded before the clock runs
    stability.classify_unstable(fixed_points.fixed_point_grid(4, 4), n_cycles=5)
    n = a.grid
    grid = {"one_call_s": [], "chunked_s": [], "one_call_cpu_s": [], "chunked_cpu_s": []}
    cls = {"one_call_s": [], "chunked_s": [], "one_call_cpu_s": [], "chunked_cpu_s": []}
    same = True
    for _ in range(a.repeat):
        t1, one = _timed(lambda: fixed_points.fixed_point_grid(n, n, chunk_rows=n), grid["one_call_cpu_s"])
        t2, cut = _timed(lambda: fixed_points.fixed_point_grid(n, n, progress=True), grid["chunked_cpu_s"])
        grid["one_call_s"].append(t1)
        grid["chunked_s"].append(t2)
        same &= all(one[k].tobytes() == cut[k].tobytes() for k in one if k != "elapsed_s")
        m = int(((one["reason"] == 0) & (one["max_abs_eig"] > 1.0)).sum())
        if a.no_classify:
            continue
        t3, c1 = _timed(lambda: stability.classify_unstable(one, n_cycles=a.cycles, chunk_points=max(m, 1)),
                        cls["one_call_cpu_s"])
        t4, c2 = _timed(lambda: stability.classify_unstable(one, n_cycles=a.cycles, progress=True),
                        cls["chunked_cpu_s"])
        cls["one_call_s"].append(t3)
        cls["chunked_s"].append(t4)
        same &= c1.tobytes() == c2.tobytes()
    threads = numba.get_num_threads()
    out = {"grid": "%d x %d" % (n, n), "numba_threads": threads, "rounds": a.repeat,
           "rows_per_call": chunk_size(n, threads), "unstable_points": m,
           "points_per_call": chunk_size(m, threads), "same_bits": bool(same),
           "load_average_1min": os.getloadavg()[0]}
    for name, d in (("fixed_point_grid", grid), ("classify_unstable", cls)):
        if not d["one_call_s"]:
            continue
        one, cut = statistics.median(d["one_call_s"]), statistics.median(d["chunked_s"])
        paired = sorted(c / o for c, o in zip(d["chunked_s"], d["one_call_s"]))
        cpu = sorted(c / o for c, o in zip(d["chunked_cpu_s"], d["one_call_cpu_s"]))
        out[name] = {"one_call_median_s": round(one, 3), "chunked_median_s": round(cut, 3),
                     "cpu_chunked_over_one_call_per_round_median": round(statistics.median(cpu), 3),
                     "cpu_chunked_over_one_call_per_round_min_max": [round(cpu[0], 3), round(cpu[-1], 3)],
                     "chunked_over_one_call_of_medians": round(cut / one, 3),
                     "chunked_over_one_call_per_round_median": round(statistics.median(paired), 3),
                     "chunked_over_one_call_per_round_min_max": [round(paired[0], 3), round(paired[-1], 3)],
                     "one_call_s": [round(t, 3) for t in d["one_call_s"]],
                     "chunked_s": [round(t, 3) for t in d["chunked_s"]],
                     "one_call_cpu_s": [round(t, 3) for t in d["one_call_cpu_s"]],
                     "chunked_cpu_s": [round(t, 3) for t in d["chunked_cpu_s"]]}
    os.makedirs(RESULTS_DIR, exist_ok=True)
    with open(os.path.join(RESULTS_DIR, "progress_chunks.json"), "w") as f:
        json.dump(out, f, indent=1)
    json.dump(out, sys.stdout, indent=1)
    sys.stdout.write("\n")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
