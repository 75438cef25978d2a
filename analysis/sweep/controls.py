"""Control sets beta = (T [Nm], dzeta_lim [Nms]) for sweeps."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

T_RANGE_NM = (0.1, 0.3)          # experiment's control range (paper Table I)
DZETA_RANGE_NMS = (0.04, 0.07)


class ControlsUnavailableError(RuntimeError):
    """The requested control set cannot be built (e.g. no fixed-point module)."""


def box_controls(n: int, T_range_Nm: tuple[float, float] = T_RANGE_NM,
                 dzeta_range_Nms: tuple[float, float] = DZETA_RANGE_NMS) -> dict[str, Any]:
    """Uniform n x n grid over the box; dict T_Nm, dzeta_lim_Nms (flat, T fastest)."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError("grid must be an int >= 1 points per axis, got %r" % (n,))
    ts = np.linspace(T_range_Nm[0], T_range_Nm[1], n) if n > 1 else np.array([np.mean(T_range_Nm)])
    ds = (np.linspace(dzeta_range_Nms[0], dzeta_range_Nms[1], n) if n > 1
          else np.array([np.mean(dzeta_range_Nms)]))
    T, D = np.meshgrid(ts, ds)
    return {"T_Nm": T.ravel(), "dzeta_lim_Nms": D.ravel(), "extra": {}, "kind": "box",
            "skipped": 0}


def fixed_point_controls(n: int = 30, cache_path: str | None = None,
                         grid_result: dict[str, Any] | None = None) -> dict[str, Any]:
    """Fixed-point controls beta* of an n x n (take-off angle, energy) grid (Figs. 4, 5a),
    from analysis.fixed_points. Points without a fixed point are skipped.

    Returns dict T_Nm, dzeta_lim_Nms, extra (phi_rad, energy_J, max_abs_eig per
    control), skipped (count), kind. cache_path: fixed_points.npz reused if its
    grid is n x n, else computed and written there.
    """
    try:
        from analysis import fixed_points
    except ImportError as exc:
        raise ControlsUnavailableError(
            "fixed-point controls need analysis.fixed_points (%s); use --controls box" % exc)
    res = grid_result
    if res is None and cache_path and os.path.isfile(cache_path):
        res = fixed_points.load_npz(cache_path)
        if res["reason"].shape != (n, n):
            res = None
    if res is None:
        if n < 2:
            raise ValueError("the fixed-point grid needs at least 2 points per axis, got %d" % n)
        res = fixed_points.fixed_point_grid(n, n)
        if cache_path:
            fixed_points.save_npz(res, cache_path)
    T = np.asarray(res["T_Nm"], dtype=float).ravel()
    dz = np.asarray(res["dzeta_Nms"], dtype=float).ravel()
    ok = np.isfinite(T) & np.isfinite(dz) & (dz > 0.0)
    if not ok.any():
        raise ControlsUnavailableError("the %d x %d fixed-point grid has no fixed point" % (n, n))
    extra = {k: np.asarray(res[k], dtype=float).ravel()[ok]
             for k in ("phi_rad", "energy_J", "max_abs_eig") if k in res}
    return {"T_Nm": T[ok], "dzeta_lim_Nms": dz[ok], "extra": extra, "kind": "fixed-points",
            "skipped": int((~ok).sum())}
