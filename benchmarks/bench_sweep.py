"""Benchmark of the sweep engine: the Fig. 7 sweep (900 controls x 20 s at
dt = 2e-4 s, target <= 15 s on the 2-core machine) and the worker layouts
(processes x numba threads, chunk size) that decide the runner's default.

    .venv/bin/python benchmarks/bench_sweep.py [--robots 900] [--duration 20] [--layouts] [--fixed-points]
Prints a table and writes bench_sweep.json beside this file (or --json PATH).
Wall times include starting the worker pool (what a user of `robbit sweep` waits).
"""
import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from analysis.sweep import SweepOptions, box_controls, run_sweep  # noqa: E402
from analysis.sweep.runner import DEFAULT_CHUNK, DEFAULT_THREADS, DEFAULT_WORKERS  # noqa: E402

LAYOUTS = (  # (workers, numba threads per worker, chunk size); workers 0 = in-process
    (0, 2, None), (1, 2, DEFAULT_CHUNK), (2, 1, DEFAULT_CHUNK), (2, 1, "half"), (1, 2, "half"),
)


def one(T, dz, opts, workers, threads, chunk):
    t0 = time.perf_counter()
    r = run_sweep(T, dz, opts, workers=workers, threads=threads, chunk_size=chunk, progress=False)
    wall = time.perf_counter() - t0
    steps = r["info"]["robot_steps"]
    return {"workers": workers, "threads": threads, "chunk_size": chunk, "chunks": r["info"]["chunks"],
            "wall_s": wall, "robot_steps": steps, "robot_steps_per_s": steps / wall,
            "backend": r["info"]["backend"], "finite": int(r["finite"].sum()),
            "lcp_fallbacks": int(r["lcp_fallbacks"].sum())}, r


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=900)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--dt", type=float, default=2e-4)
    ap.add_argument("--layouts", action="store_true", help="also time every layout in LAYOUTS")
    ap.add_argument("--repeat", type=int, default=1, help="runs per layout (the best is kept)")
    ap.add_argument("--fixed-points", action="store_true",
                    help="also time the Fig. 7 set proper: the fixed-point controls of the 30 x 30 grid")
    ap.add_argument("--json", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "bench_sweep.json"))
    a = ap.parse_args(argv)
    g = int(np.ceil(np.sqrt(a.robots)))
    c = box_controls(g)
    T, dz = c["T_Nm"][:a.robots], c["dzeta_lim_Nms"][:a.robots]
    opts = SweepOptions(duration_s=a.duration, dt_s=a.dt)
    run_sweep(T[:2], dz[:2], SweepOptions(duration_s=0.01), workers=0, progress=False)  # numba cache load
    rows = []
    default, _ = one(T, dz, opts, None, None, DEFAULT_CHUNK)
    default["name"] = "default (%d x %d, chunk %d)" % (DEFAULT_WORKERS, DEFAULT_THREADS, DEFAULT_CHUNK)
    rows.append(default)
    if a.layouts:
        for w, th, ch in LAYOUTS:
            chunk = T.size if ch is None else ((T.size + 1) // 2 if ch == "half" else ch)
            best = None
            for _ in range(max(1, a.repeat)):
                r, _ = one(T, dz, opts, w, th, chunk)
                if best is None or r["wall_s"] < best["wall_s"]:
                    best = r
            best["name"] = "%s x %d threads, chunk %d" % ("in-process" if w == 0 else "%d proc" % w, th, chunk)
            rows.append(best)
    fp = None
    if a.fixed_points:
        from analysis.sweep.controls import fixed_point_controls
        t0 = time.perf_counter()
        ctl = fixed_point_controls(30)
        t_fp = time.perf_counter() - t0
        fp, _ = one(ctl["T_Nm"], ctl["dzeta_lim_Nms"], opts, None, None, DEFAULT_CHUNK)
        fp["name"] = "fixed-point controls of 30 x 30 (%d)" % ctl["T_Nm"].size
        fp["fixed_point_grid_s"] = t_fp
        rows.append(fp)
    print("%-40s %7s %8s %9s %15s %8s" % ("layout", "robots", "chunks", "wall [s]", "robot-steps/s", "ns/step"))
    for r in rows:
        print("%-40s %7d %8d %9.2f %15.3g %8.1f" % (r["name"], r["robot_steps"] // int(round(a.duration / a.dt)),
                                                 r["chunks"], r["wall_s"], r["robot_steps_per_s"],
                                                 1e9 / r["robot_steps_per_s"]))
    print("Fig. 7 sweep target <= 15 s: default %.2f s (%s); load average %.2f"
          % (default["wall_s"], "met" if default["wall_s"] <= 15.0 else "NOT met", os.getloadavg()[0]))
    if fp:
        print("fixed-point grid 30 x 30 (controls): %.2f s" % fp["fixed_point_grid_s"])
    res = {"rows": rows, "duration_s": a.duration, "dt_s": a.dt, "cpus": os.cpu_count(),
           "loadavg_1min": os.getloadavg()[0], "target_s": 15.0}
    with open(a.json, "w") as f:
        json.dump(res, f, indent=1, sort_keys=True)
    print("wrote %s" % a.json)


if __name__ == "__main__":
    main()
