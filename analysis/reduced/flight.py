"""Ballistic flight without torque (paper eqs. 12-14)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

from analysis.reduced.shapes import contact

FLIGHT_SCAN_S = 2e-3
FLIGHT_MAX_S = 3.0


@njit(cache=True)
def gap_m(sh: npt.NDArray[np.float64], g: float, y0: float, vy0: float, phi0: float, w: float, t: float) -> float:
    """Height [m] of the shape's lowest point at flight time t [s] (eq. 12 left side)."""
    return y0 + vy0 * t - 0.5 * g * t * t + contact(sh, phi0 + w * t)[1]


@njit(cache=True)
def gap_rate(sh: npt.NDArray[np.float64], g: float, vy0: float, phi0: float, w: float, t: float) -> float:
    """d gap / dt [m/s]; uses d sigma_y / d phi = sigma_x."""
    return vy0 - g * t + contact(sh, phi0 + w * t)[0] * w


@njit(cache=True)
def flight_time_s(sh: npt.NDArray[np.float64], g: float, y0: float, vy0: float, phi0: float, w: float) -> float:
    """First touchdown time [s] > 0 of eq. 12, or -1.0 if none within FLIGHT_MAX_S.

    The gap starts at 0 with positive slope (eq. 6), so scan forward for the first
    sign change, then refine by safeguarded Newton on the bracket.
    """
    lo = 0.0
    # start just past t = 0 where the gap is (analytically) zero
    t = 1e-7
    if gap_m(sh, g, y0, vy0, phi0, w, t) <= 0.0:
        return -1.0
    lo = t
    hi = -1.0
    while t < FLIGHT_MAX_S:
        t2 = t + FLIGHT_SCAN_S
        if gap_m(sh, g, y0, vy0, phi0, w, t2) <= 0.0:
            lo = t
            hi = t2
            break
        t = t2
    if hi < 0.0:
        return -1.0
    x = 0.5 * (lo + hi)
    for _ in range(60):
        f = gap_m(sh, g, y0, vy0, phi0, w, x)
        if f > 0.0:
            lo = x
        else:
            hi = x
        d = gap_rate(sh, g, vy0, phi0, w, x)
        xn = x - f / d if d != 0.0 else 0.5 * (lo + hi)
        if not (lo < xn < hi):
            xn = 0.5 * (lo + hi)
        if abs(xn - x) < 1e-15 or hi - lo < 1e-15:
            x = xn
            break
        x = xn
    return x
