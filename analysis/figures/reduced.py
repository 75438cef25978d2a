"""The reduced model's figures from the fixed-point grid: Figs. 4a/4b and 5a, and Fig. 7
from rest over a subgrid of the fixed-point controls (PNG plus their npz results)."""

from __future__ import annotations

import os
import sys
import time
from typing import Any

import numpy as np

from analysis import fixed_points, stability
from analysis.figures.fig7 import fig7
from analysis.figures.fig5b import fig5b
from analysis.figures.maps import fig4, fig5a
from analysis.figures.tables import counts_text, demand_lines, types_lines
from analysis.friction import demand_summary, touchdown_friction_demand
from analysis.reduced.return_map import OK
from analysis.reduced.simulate import simulate_reduced_batch
from atomic_io import atomic_write


def performance(res: fixed_points.GridResult, n_sub: int = 30, duration_s: float = 20.0, dt_s: float = 5e-4,
                resume: str = "touchdown") -> dict[str, Any]:
    """Simulate the reduced model from rest with the fixed-point controls of an n_sub x n_sub
    subgrid; returns a dict of arrays (speed, impulse per distance, max |eig|, beta)."""
    nE, nP = res["reason"].shape
    ii = np.unique(np.linspace(0, nE - 1, min(n_sub, nE)).round().astype(int))
    jj = np.unique(np.linspace(0, nP - 1, min(n_sub, nP)).round().astype(int))
    sel = np.zeros_like(res["reason"], dtype=bool)
    sel[np.ix_(ii, jj)] = True
    sel &= res["reason"] == OK
    T = res["T_Nm"][sel]
    dz = res["dzeta_Nms"][sel]
    # the reduced model is only trusted in the actuator's plausible range
    keep = (T <= 5.0) & (dz <= 0.5)
    T = T[keep]
    dz = dz[keep]
    sims = simulate_reduced_batch(T, dz, duration_s, resume, 0.1, dt_s)
    return {"T_Nm": T, "dzeta_Nms": dz, "max_abs_eig": res["max_abs_eig"][sel][keep],
            "phi_rad": res["phi_rad"][sel][keep], "energy_J": res["energy_J"][sel][keep],
            "mean_speed_m_per_s": sims["mean_speed_m_per_s"],
            "impulse_per_distance_Ns": sims["impulse_per_distance_Ns"],
            "gait_period_s": sims["gait_period_s"], "duration_s": np.float64(duration_s)}


def fig7_reduced(perf: dict[str, Any], out_dir: str) -> tuple[str, float]:
    """Fig. 7 from the reduced model's runs from rest; returns (path, eps fitted)."""
    arrays = {"mean_speed_m_per_s": perf["mean_speed_m_per_s"], "impulse_per_distance_Ns": perf["impulse_per_distance_Ns"],
              "max_abs_eig": perf["max_abs_eig"]}
    r = fig7(arrays, os.path.join(out_dir, "fig7_reduced_speed_vs_impulse.png"),
             title="Reduced model from rest, %g s runs (second half)" % float(perf["duration_s"]))
    return r["path"], r["epsilon_fit"]


def _say(msg, quiet):
    if not quiet:
        sys.stderr.write(msg + "\n")
        sys.stderr.flush()


def compute(grid: int = 150, n_cycles: int = 150, quiet: bool = False, **kw: Any) -> fixed_points.GridResult:
    """Fixed-point grid plus stability classification; returns the result dict."""
    _say("fixed points: %d x %d grid ..." % (grid, grid), quiet)
    res = fixed_points.fixed_point_grid(grid, grid, progress=not quiet, **kw)
    _say("  %.1f s; %s" % (res["elapsed_s"], counts_text(fixed_points.reason_counts(res))), quiet)
    t0 = time.perf_counter()
    _say("stability: classifying %d unstable fixed points ..." % int(np.sum(res["max_abs_eig"] > 1.0)), quiet)
    res["unstable_class"] = stability.classify_unstable(res, n_cycles=n_cycles, progress=not quiet)
    res["classify_elapsed_s"] = np.float64(time.perf_counter() - t0)
    to = counts_text(stability.class_counts(res["unstable_class"]))
    _say("  %.1f s; the unstable points converge to: %s" % (res["classify_elapsed_s"], to), quiet)
    return res


def make_all(out_dir: str, grid: int = 150, n_sub: int = 30, duration_s: float = 20.0,
             res: fixed_points.GridResult | None = None, quiet: bool = False) -> list[str]:
    """Compute (or reuse) the grid, write fixed_points.npz, performance.npz and the PNGs; returns paths."""
    os.makedirs(out_dir, exist_ok=True)
    if res is None:
        res = compute(grid, quiet=quiet)
    demand = res["touchdown_friction_demand"] = touchdown_friction_demand(res)
    _say("\n".join(demand_lines(demand_summary(demand, res["T_Nm"]))), quiet)
    fixed_points.save_npz(res, os.path.join(out_dir, "fixed_points.npz"))
    paths = fig4(res, out_dir, demand)
    paths.append(fig5a(res, out_dir, res.get("unstable_class"), demand))
    p5b, chosen = fig5b(res, out_dir)
    paths.append(p5b)
    _say("\n".join(types_lines(chosen)), quiet)
    _say("performance: simulating the fixed-point controls of a %d x %d subgrid from rest ..." % (n_sub, n_sub),
         quiet)
    perf = performance(res, n_sub, duration_s)
    p7, eps = fig7_reduced(perf, out_dir)
    perf["epsilon_fit"] = np.float64(eps)
    with atomic_write(os.path.join(out_dir, "performance.npz"), "wb") as f:
        np.savez_compressed(f, **perf)
    paths.append(p7)
    _say("  cube restitution fitted to the best stable points: eps = %.3f" % eps, quiet)
    return paths
