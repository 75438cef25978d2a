"""Impulse-actuated cube for comparison (paper eqs. 20-21, Fig. 6).

Mass: eq. 21's m is the translating mass m = m_S + m_R = 1.405 kg (the cube carries
its flywheel, as the disc does), I_S the body's. The paper's section II-C names m_S;
BODY_ONLY (m = m_S = 0.974 kg) gives the restitution fit that way too."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from analysis.reduced.params import TABLE_I, Params

BODY_ONLY = Params(m_R_kg=0.0)  # eq. 21 with m = m_S only

PAPER_EPSILON = 0.87  # restitution at which the paper's cube matches the best disc points


def cube_diagonal_m(R_m: float = 0.2, a_m: float = 0.1) -> float:
    """Face diagonal l = 2 (R - a) [m] matching the off-centred disc."""
    return 2.0 * (R_m - a_m)


def cube_impulse_per_distance_Ns(speed_m_per_s: npt.ArrayLike, epsilon: float = 0.0, l_m: float | None = None,
                                 alpha_rad: float = math.pi / 4,
                                 params: Params | None = None) -> npt.NDArray[np.float64]:
    """Eq. 21: impulse per travelled distance [Ns] = g (m l^2 + I_S)(1 - eps) / (2 l u sin alpha)."""
    p = params or TABLE_I
    l = cube_diagonal_m() if l_m is None else l_m
    u = np.asarray(speed_m_per_s, dtype=float)
    if np.any(u <= 0.0):
        raise ValueError("cube speed must be > 0 m/s")
    if not (0.0 <= epsilon <= 1.0):
        raise ValueError("restitution epsilon must be in [0, 1], got %r" % (epsilon,))
    return p.g_m_per_s2 * (p.m_kg * l * l + p.I_S_kgm2) * (1.0 - epsilon) / (2.0 * l * u * math.sin(alpha_rad))


def cube_takeoff_velocity(dzeta_Nms: float, l_m: float | None = None, alpha_rad: float = math.pi / 4,
                          params: Params | None = None) -> tuple[float, float, float]:
    """Eq. 20 from rest: (vx [m/s], vy [m/s], dphi [rad/s]) after an impulse dzeta [Nms]."""
    p = params or TABLE_I
    l = cube_diagonal_m() if l_m is None else l_m
    c = dzeta_Nms / (p.m_kg * l * l + p.I_S_kgm2)
    return c * l * math.cos(alpha_rad), c * l * math.sin(alpha_rad), -c


def fit_epsilon(speed_m_per_s: npt.ArrayLike, impulse_per_distance_Ns: npt.ArrayLike, l_m: float | None = None,
                alpha_rad: float = math.pi / 4, params: Params | None = None) -> float:
    """Restitution epsilon [-] whose eq. 21 curve best fits (speed, impulse per distance) points.

    Least squares in log space (eq. 21 is a power law in u): log(1 - eps) is the mean
    of log(y_i) - log(eq21(u_i, eps=0)). Points with non-positive or non-finite values
    are ignored; clipped to [0, 1).
    """
    u = np.asarray(speed_m_per_s, dtype=float).ravel()
    y = np.asarray(impulse_per_distance_Ns, dtype=float).ravel()
    good = np.isfinite(u) & np.isfinite(y) & (u > 0.0) & (y > 0.0)
    if not good.any():
        raise ValueError("fit_epsilon needs at least one point with positive speed and impulse per distance")
    base = cube_impulse_per_distance_Ns(u[good], 0.0, l_m, alpha_rad, params)
    one_minus = math.exp(float(np.mean(np.log(y[good]) - np.log(base))))
    return float(min(max(1.0 - one_minus, 0.0), 1.0 - 1e-12))


def best_disc_points(speed_m_per_s: npt.ArrayLike, impulse_per_distance_Ns: npt.ArrayLike,
                     max_abs_eig: npt.ArrayLike | None = None, fraction: float = 0.2) -> npt.NDArray[np.bool_]:
    """The disc points the cube's restitution is fitted to (the paper's 'best' points):
    forward, finite, stable where eigenvalues are given (max |eig| < 1), and among the
    lowest ``fraction`` in impulse per distance relative to the eps = 0 cube at the same
    speed. Returns a boolean mask."""
    u = np.asarray(speed_m_per_s, dtype=float)
    y = np.asarray(impulse_per_distance_Ns, dtype=float)
    good = np.isfinite(u) & np.isfinite(y) & (u > 0.0) & (y > 0.0)
    if max_abs_eig is not None:
        good &= np.asarray(max_abs_eig, dtype=float) < 1.0
    if not good.any():
        return good
    ratio = np.full(u.shape, np.inf)
    ratio[good] = y[good] / cube_impulse_per_distance_Ns(u[good], 0.0)
    return good & (ratio <= np.quantile(ratio[good], fraction))
