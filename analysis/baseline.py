"""Reference implementation in plain SciPy: the paper's per-point fmincon-style search.

Independent of the numba kernels (own disc equations, solve_ivp with events,
brentq for the flight time), so it doubles as a cross-check of the return map
and as the speed baseline of benchmarks/bench_fixed_points.py.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, minimize

from analysis.reduced.params import TABLE_I, Params

R_M = 0.2
A_M = 0.1


def _disc_rhs(T, p, R, a):
    m, I, g = p.m_kg, p.I_S_kgm2, p.g_m_per_s2

    def f(t, z):
        s = math.sin(z[0])
        c = math.cos(z[0])
        return [z[1], -(T + m * g * a * s + m * a * R * z[1] ** 2 * s) / (m * R * R + m * a * a + I - 2 * m * R * a * c)]
    return f


def _to_touchdown(phi0, dphi0, dz, p, R, a):
    """Take-off (eq. 11), flight (eqs. 12-14), touchdown (eq. 5); returns (phi_TD, dphi_TD+, w_fly, t_F)."""
    m, I, g = p.m_kg, p.I_S_kgm2, p.g_m_per_s2
    y0 = R - a * math.cos(phi0)
    vx = (a * math.cos(phi0) - R) * dphi0
    vy = a * math.sin(phi0) * dphi0
    w = dphi0 + dz / I
    gap = lambda t: y0 + vy * t - 0.5 * g * t * t + a * np.cos(phi0 + w * t) - R
    ts = np.arange(1e-7, 3.0, 1e-3)
    vals = gap(ts)
    idx = np.nonzero(vals <= 0.0)[0]
    if idx.size == 0 or idx[0] == 0:
        return None
    tF = brentq(gap, ts[idx[0] - 1], ts[idx[0]], xtol=1e-15)
    phiT = phi0 + w * tF
    vyT = vy - g * tF
    # eq. 5 with M = diag(m, m, I): u+ = (I - M^-1 J^T (J M^-1 J^T)^-1 J) u-
    sx, sy = -a * math.sin(phiT), a * math.cos(phiT) - R
    M = np.diag([m, m, I])
    Jc = np.array([[1.0, 0.0, -sy], [0.0, 1.0, sx]])
    Mi = np.linalg.inv(M)
    u = np.array([vx, vyT, w])
    u_post = u - Mi @ Jc.T @ np.linalg.solve(Jc @ Mi @ Jc.T, Jc @ u)
    return phiT, u_post[2], w, tF


def scipy_return_map(phi0: float, dphi0: float, T: float, dz: float, params: Params | None = None,
                     R: float = R_M, a: float = A_M, rtol: float = 1e-11,
                     atol: float = 1e-12) -> npt.NDArray[np.float64] | None:
    """Brake-to-brake map with solve_ivp; returns (phi1, dphi1) or None."""
    p = params or TABLE_I
    td = _to_touchdown(phi0, dphi0, dz, p, R, a)
    if td is None:
        return None
    phiT, wT, w, _ = td
    k = p.k_Nms_per_rad_s

    def brake(t, z):
        return k * (w + T * t / p.I_R_kgm2 - z[1]) - dz
    brake.terminal = True  # type: ignore[attr-defined]  # solve_ivp reads its events' attributes
    brake.direction = 1  # type: ignore[attr-defined]
    sol = solve_ivp(_disc_rhs(T, p, R, a), (0.0, 3.0), [phiT, wT], events=brake, rtol=rtol, atol=atol,
                    method="DOP853")
    if sol.t_events[0].size == 0:
        return None
    return sol.y_events[0][0]


def paper_cost(beta: Sequence[float] | npt.NDArray[np.float64], phi0: float, dphi0: float,
               params: Params | None = None, R: float = R_M, a: float = A_M) -> float:
    """Eq. 16: stop the stance when phi returns to phi0, compare rate and transferred impulse."""
    T, dz = beta
    p = params or TABLE_I
    if T <= 0 or dz <= 0:
        return 10.0
    td = _to_touchdown(phi0, dphi0, dz, p, R, a)
    if td is None:
        return 10.0
    phiT, wT, w, _ = td

    def back(t, z):
        return z[0] - phi0
    back.terminal = True  # type: ignore[attr-defined]  # solve_ivp reads its events' attributes
    back.direction = -1  # type: ignore[attr-defined]
    sol = solve_ivp(_disc_rhs(T, p, R, a), (0.0, 3.0), [phiT, wT], events=back, rtol=1e-9, atol=1e-11)
    if sol.t_events[0].size == 0:
        return 10.0
    t1 = sol.t_events[0][0]
    dphi1 = sol.y_events[0][0][1]
    dz1 = p.k_Nms_per_rad_s * (w + T * t1 / p.I_R_kgm2 - dphi1)
    return math.sqrt(((dphi0 - dphi1) / dphi0) ** 2 + ((dz - dz1) / dz) ** 2)


def fmincon_like(phi0: float, dphi0: float, beta0: tuple[float, float] = (0.2, 0.05),
                 params: Params | None = None) -> tuple[npt.NDArray[np.float64], float, int]:
    """Per-point constrained search with SLSQP (the paper used Matlab's fmincon).

    If beta0 is infeasible (cost 10), start from the best of a coarse guess grid.
    Returns (beta, cost, evaluations).
    """
    extra = 0
    if paper_cost(beta0, phi0, dphi0, params) >= 10.0:
        guesses = [(T, d) for T in (0.1, 0.2, 0.4, 0.8) for d in (0.03, 0.05, 0.07)]
        costs = [paper_cost(b, phi0, dphi0, params) for b in guesses]
        extra = len(guesses)
        beta0 = guesses[int(np.argmin(costs))]
    r = minimize(paper_cost, np.asarray(beta0, dtype=float), args=(phi0, dphi0, params), method="SLSQP",
                 bounds=[(0.005, 5.0), (0.002, 0.3)], options={"ftol": 1e-10, "maxiter": 200})
    return r.x, float(r.fun), int(r.nfev) + 1 + extra
