"""Benchmark: fixed-point grid + stability vs a per-point SciPy (fmincon-style) search.

Run: .venv/bin/python benchmarks/bench_fixed_points.py [--grid 150] [--baseline-points 6]
Prints the grid time, the per-point baseline time (extrapolated to the grid),
the speed-up, and how far the baseline's beta lies from the Newton beta*.
"""
import argparse
import json
import sys
import time

import numpy as np

from analysis import baseline, fixed_points, stability
from analysis.reduced.return_map import OK


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", type=int, default=150)
    ap.add_argument("--baseline-points", type=int, default=6)
    ap.add_argument("--no-classify", action="store_true", help="skip the period classification of unstable points")
    a = ap.parse_args(argv)

    t0 = time.perf_counter()
    fixed_points.fixed_point_grid(4, 4)
    stability.classify_unstable(fixed_points.fixed_point_grid(4, 4), n_cycles=5)
    jit_s = time.perf_counter() - t0

    t0 = time.perf_counter()
    res = fixed_points.fixed_point_grid(a.grid, a.grid)
    grid_s = time.perf_counter() - t0
    cls_s = 0.0
    classes = None
    if not a.no_classify:
        t0 = time.perf_counter()
        classes = stability.class_counts(stability.classify_unstable(res))
        cls_s = time.perf_counter() - t0
    ok = res["reason"] == OK
    n_ok = int(ok.sum())

    rng = np.random.default_rng(0)
    idx = np.argwhere(ok)
    pick = idx[rng.choice(len(idx), size=min(a.baseline_points, len(idx)), replace=False)]
    times = []
    errs = []
    for i, j in pick:
        phi0 = float(res["phi_rad"][i, j])
        dphi0 = float(res["dphi0_rad_s"][i, j])
        t0 = time.perf_counter()
        beta, cost, nfev = baseline.fmincon_like(phi0, dphi0)
        times.append(time.perf_counter() - t0)
        errs.append(float(np.max(np.abs(beta - [res["T_Nm"][i, j], res["dzeta_Nms"][i, j]]))))
    base_pp = float(np.mean(times))
    ours_pp = grid_s / max(n_ok, 1)
    out = {
        "grid": "%d x %d" % (a.grid, a.grid), "fixed_points_found": n_ok,
        "jit_warmup_s": round(jit_s, 2), "grid_with_eigenvalues_s": round(grid_s, 3),
        "classify_unstable_s": round(cls_s, 3), "unstable_converge_to": classes,
        "stable": int((res["max_abs_eig"][ok] < 1.0).sum()), "total_s": round(grid_s + cls_s, 3),
        "ours_per_fixed_point_ms": round(1e3 * ours_pp, 4),
        "baseline_per_point_s": round(base_pp, 4), "baseline_points": len(times),
        "baseline_extrapolated_grid_s": round(base_pp * n_ok, 1),
        "speedup_per_point": round(base_pp / ours_pp, 1),
        "max_residual": float(np.nanmax(res["residual"])) if n_ok else None,
        "baseline_vs_newton_max_abs_beta_diff": max(errs) if errs else None,
    }
    json.dump(out, sys.stdout, indent=1)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
