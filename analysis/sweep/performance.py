"""Performance from rest (paper section III-C, Figs. 3 and 7): sweep the
full frictional model from rest over a control set, fit the cube of eq. 21
to the best points, compare terminal speeds with the no-slip reduced model,
and write the figures and a summary.json."""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from . import controls as C
from analysis.figures.box_maps import box_maps
from analysis.figures.fig3 import fig3
from analysis.figures.fig7 import fig7, usable
from .runner import SweepOptions, run_sweep, write_outputs, DEFAULT_CHUNK
from .store import atomic_write_bytes
from .trajectory import FIG3_DZETA_NMS, FIG3_T_NM, fig3_shapes, simulate_trajectory


def build_controls(kind: str, grid: int, out_dir: str | None = None,
                   fixed_points_npz: str | None = None) -> dict[str, Any]:
    """Control set 'box' (grid x grid over the experiment's range) or 'fixed-points'
    (the fixed-point controls of a grid x grid analysis grid, cached in out_dir)."""
    if kind == "box":
        return C.box_controls(grid)
    if kind == "fixed-points":
        cache = fixed_points_npz or (os.path.join(out_dir, "fixed_points.npz") if out_dir else None)
        return C.fixed_point_controls(grid, cache_path=cache)
    raise ValueError("controls must be 'box' or 'fixed-points', got %r" % (kind,))


def compare_reduced(arrays: Mapping[str, npt.NDArray[Any]], options: SweepOptions, dt_s: float = 5e-4,
                    ) -> tuple[npt.NDArray[np.float64] | None, dict[str, Any]]:
    """Terminal (second-half) speed of the no-slip reduced model for the same
    controls; returns (reduced speeds m/s or None, agreement dict or reason)."""
    try:
        from analysis.reduced.simulate import simulate_reduced_batch
    except ImportError as exc:
        return None, {"available": False, "reason": "analysis.reduced.simulate missing: %s" % exc}
    if options.shape[0] != "disc":
        return None, {"available": False, "reason": "reduced comparison only for the disc"}
    from analysis.reduced.shapes import OffsetDisc
    t0 = time.perf_counter()
    r = simulate_reduced_batch(arrays["T_Nm"], arrays["dzeta_lim_Nms"], options.duration_s, options.resume,
                               options.pause_s, dt_s, shape=OffsetDisc(options.shape[1], options.shape[2]),
                               params=_reduced_params(options.params))
    wall = time.perf_counter() - t0
    ur = np.asarray(r["mean_speed_m_per_s"], dtype=float)
    uf = np.asarray(arrays["mean_speed_m_per_s"])
    agr = agreement(uf, ur, wall, dt_s)
    # the actuator's range (Table I) separately: the high-torque fixed points differ most
    inside = np.asarray(arrays["T_Nm"]) <= 0.3
    agr["flywheel_torque_le_0.3Nm"] = agreement(uf[inside], ur[inside]) if inside.sum() > 2 else None
    return ur, agr


def _reduced_params(robot: dict[str, Any] | None) -> Any:
    """The reduced model's parameters of the robot overrides ``robot`` (None: Table I)."""
    if robot is None:
        return None
    from analysis.reduced.params import TABLE_I, Params

    return Params(m_S_kg=robot.get("m_S_kg", TABLE_I.m_S_kg), m_R_kg=robot.get("m_R_kg", TABLE_I.m_R_kg),
                  I_S_kgm2=robot.get("I_S_kgm2", TABLE_I.I_S_kgm2), I_R_kgm2=robot.get("I_R_kgm2", TABLE_I.I_R_kgm2),
                  g_m_per_s2=robot.get("g_m_s2", TABLE_I.g_m_per_s2))


def agreement(u_full: npt.NDArray[np.float64], u_red: npt.NDArray[np.float64], wall_s: float = float("nan"),
              dt_s: float | None = None) -> dict[str, Any]:
    """Agreement of full-model and reduced-model speeds (m/s)."""
    ok = np.isfinite(u_full) & np.isfinite(u_red)
    d = np.abs(u_full[ok] - u_red[ok])
    rel = d / np.maximum(np.abs(u_red[ok]), 0.05)
    corr = float(np.corrcoef(u_full[ok], u_red[ok])[0, 1]) if ok.sum() > 2 else float("nan")
    return {"available": True, "n": int(ok.sum()), "median_abs_diff_m_per_s": _f(np.median(d)) if d.size else None,
            "p90_abs_diff_m_per_s": _f(np.percentile(d, 90)) if d.size else None,
            "share_within_10pct": _f(np.mean(rel <= 0.1)) if d.size else None,
            "pearson_r": _f(corr), "median_full_m_per_s": _f(np.median(u_full[ok])) if d.size else None,
            "median_reduced_m_per_s": _f(np.median(u_red[ok])) if d.size else None,
            "reduced_dt_s": dt_s, "reduced_wall_s": _f(wall_s)}


def run_fig3(out_dir: str, options: SweepOptions, duration_s: float = 4.0) -> tuple[str, list[dict[str, Any]]]:
    """CoM paths of the disc and the two ellipses at T = 0.38 Nm, dzeta_lim = 0.052 Nms."""
    paths = []
    stats = []
    for label, spec in fig3_shapes():
        o = SweepOptions(duration_s=duration_s, dt_s=options.dt_s, pause_s=options.pause_s,
                         resume=options.resume, shape=spec, params=options.params)
        tr = simulate_trajectory(FIG3_T_NM, FIG3_DZETA_NMS, o)
        paths.append((label, tr))
        stats.append({"shape": label, "x_final_m": _f(tr["x_final_m"]), "brakes": int(tr["brake_t_s"].size),
                      "max_height_m": _f(np.max(tr["y_m"]))})
    p = fig3(paths, os.path.join(out_dir, "fig3_shapes.png"), FIG3_T_NM, FIG3_DZETA_NMS)
    return p, stats


def run_performance(out_dir: str, controls: str = "fixed-points", grid: int = 30, duration_s: float = 20.0,
                    dt_s: float = 2e-4, resume: str = "touchdown", pause_s: float = 0.1, workers: int | None = None,
                    threads: int | None = None, scheduler: Any = None, chunk_size: int = DEFAULT_CHUNK,
                    progress: bool = True, make_figures: bool = True, with_fig3: bool = True,
                    fig3_duration_s: float = 4.0, with_reduced: bool = True, reduced_dt_s: float = 5e-4,
                    overwrite: bool = False, fixed_points_npz: str | None = None,
                    log: Callable[[str], object] | None = None,
                    robot: dict[str, Any] | None = None) -> dict[str, Any]:
    """Everything `robbit sweep` does; returns the summary dict (also summary.json).
    ``robot``: the RobotParams fields of a plant file (its disc the foot), or None
    (Table I); the controls are built as without it."""
    log = log or (lambda msg: sys.stderr.write(msg + "\n"))
    os.makedirs(out_dir, exist_ok=True)
    opts = (SweepOptions(duration_s=duration_s, dt_s=dt_s, pause_s=pause_s, resume=resume) if robot is None else
            SweepOptions(duration_s=duration_s, dt_s=dt_s, pause_s=pause_s, resume=resume,
                         shape=("disc", robot["R_m"], robot["a_m"]), params=dict(robot)))
    t0 = time.perf_counter()
    ctl = build_controls(controls, grid, out_dir, fixed_points_npz)
    t_ctl = time.perf_counter() - t0
    n = ctl["T_Nm"].size
    log("sweep: %d %s controls (%d grid points without a fixed point skipped), %g s at dt %g s, "
        "torque resumes at %s" % (n, controls, ctl["skipped"], duration_s, dt_s, resume))
    res = run_sweep(ctl["T_Nm"], ctl["dzeta_lim_Nms"], opts, out_dir=out_dir, chunk_size=chunk_size,
                    workers=workers, threads=threads, scheduler=scheduler, progress=progress,
                    extra=ctl["extra"], overwrite=overwrite, meta={"controls": controls, "grid": grid})
    info = res.pop("info")
    summary = _summary(res, info, controls, grid, n, ctl["skipped"], t_ctl, opts, out_dir)
    if robot is not None:  # the plant file's robot it ran with (nothing without one, as before)
        summary["plant"] = {"robot": dict(robot)}
    if with_reduced and controls == "fixed-points":
        ur, agr = compare_reduced(res, opts, reduced_dt_s)
        summary["reduced_vs_full_speed"] = agr
        if ur is not None:
            res["reduced_mean_speed_m_per_s"] = ur
            write_outputs(out_dir, res, info)
    if make_figures:
        _figures(summary, res, out_dir, controls, grid, opts, with_fig3, fig3_duration_s)
    path = os.path.join(out_dir, "summary.json")
    atomic_write_bytes(path, (json.dumps(summary, indent=1, sort_keys=True) + "\n").encode())
    summary["files"]["summary"] = path
    return summary


def _summary(res: dict[str, Any], info: dict[str, Any], controls: str, grid: int, n: int, skipped: int,
             t_ctl: float, opts: SweepOptions, out_dir: str) -> dict[str, Any]:
    """The sweep's summary: its settings, ``t_ctl`` (s, building the controls), the
    run's ``info`` (chunks, wall s, robot steps per s) and the statistics of the
    results ``res`` (mean speed m/s, impulse per distance Ns over the forward controls)."""
    u = res["mean_speed_m_per_s"]
    y = res["impulse_per_distance_Ns"]
    fwd = usable(u, y)
    summary = {
        "controls": controls, "grid": grid, "n_controls": n, "skipped_no_fixed_point": skipped,
        "controls_s": _f(t_ctl), "duration_s": opts.duration_s, "dt_s": opts.dt_s, "resume": opts.resume,
        "pause_s": opts.pause_s,
        "backend": info["backend"], "chunks": info["chunks"], "ran_chunks": len(info["ran_chunks"]),
        "reused_chunks": len(info["reused_chunks"]), "sweep_wall_s": _f(info["wall_s"]),
        "robot_steps": info["robot_steps"],
        "robot_steps_per_s": _f(info["robot_steps"] / info["wall_s"]) if info["ran_chunks"] else None,
        "finite": int(res["finite"].sum()), "lcp_fallbacks": int(res["lcp_fallbacks"].sum()),
        "forward": int(fwd.sum()),
        "mean_speed_m_per_s": _stats(u), "impulse_per_distance_Ns": _stats(y[fwd]),
        "files": {"npz": os.path.join(out_dir, "sweep.npz"), "csv": os.path.join(out_dir, "sweep.csv")},
    }
    if "max_abs_eig" in res:
        summary["stable_fixed_points"] = int(np.sum(res["max_abs_eig"] < 1.0))
    return summary


def _figures(summary: dict[str, Any], res: dict[str, Any], out_dir: str, controls: str, grid: int,
             opts: SweepOptions, with_fig3: bool, fig3_duration_s: float) -> None:
    """Fig. 7 with its epsilon fits, the box maps (box controls) and Fig. 3 (a run of
    ``fig3_duration_s`` s) into ``out_dir``; their fits and files go into ``summary``."""
    duration_s = opts.duration_s
    f7 = fig7(res, os.path.join(out_dir, "fig7_speed_vs_impulse.png"),
              "Full model from rest (%s controls), %g s, metrics over the last %g s"
              % (controls, duration_s, duration_s / 2))
    summary["epsilon_fit"] = _f(f7["epsilon_fit"])
    summary["epsilon_fit_points"] = f7["n_best"]
    summary["epsilon_fit_most_stable"] = _f(f7["epsilon_fit_most_stable"])
    summary["epsilon_fit_most_stable_points"] = f7["n_most_stable"]
    summary["epsilon_fit_body_mass_only"] = _f(f7["epsilon_fit_body_mass_only"])
    summary["files"]["fig7"] = f7["path"]
    if controls == "box":
        summary["files"]["box_maps"] = box_maps(res, grid, os.path.join(out_dir, "box_maps.png"))
    if with_fig3:
        p3, st3 = run_fig3(out_dir, opts, fig3_duration_s)
        summary["files"]["fig3"] = p3
        summary["fig3"] = st3


def _f(v):
    v = float(v)
    return v if np.isfinite(v) else None


def _stats(a):
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    if not a.size:
        return None
    return {"min": _f(a.min()), "median": _f(np.median(a)), "max": _f(a.max())}
