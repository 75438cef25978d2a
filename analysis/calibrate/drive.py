"""The drive side from each charge: the flywheel's angular acceleration under a known
current.

The flywheel turns on its axle through the body's CoM-side disc centre, so its absolute
speed w_R = w_rel + dphi obeys I_R dw_R/dt = kt gear i - b w_rel. Speed and current
alone determine only the ratios ``A = kt gear / I_R`` [rad/s^2 per A] and ``B = b / I_R``
[1/s]: kt and I_R are not separable here (the body fit can split them). Without a
tracked pose the body's dphi is unknown and taken as 0: A then includes the body's
reaction (flagged ``body_included``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_filter

from .record import VELOCITY_LAG_S, Array, IntArray, Recording, engagement_times

EDGE_S = 0.03  # samples this close to an engagement, a release or a charge's start are left out


@dataclass(frozen=True)
class DriveFit:
    """``A_rad_s2_per_A`` = kt gear / I_R and ``B_per_s`` = b / I_R with their standard
    errors, from ``samples`` ticks of ``segments`` charge and coast stretches;
    ``rms_rad_s``: residual of the flywheel speed; ``body_included``: no pose, dphi = 0;
    ``current_lag_s``: how much later than the current reading the speed reading shows
    its effect (fitted: the drive's sampling and PDO delays)."""

    A_rad_s2_per_A: float
    A_sigma: float
    B_per_s: float
    B_sigma: float
    samples: int
    segments: int
    rms_rad_s: float
    body_included: bool
    current_lag_s: float = 0.0


def body_rate(rec: Recording) -> Array | None:
    """The body's angular velocity dphi [rad/s] at the ticks from the tracked pose
    (a Savitzky-Golay derivative over about 40 ms), or None without a pose."""
    pose = rec.pose
    if pose is None or pose.t_s.size < 15:
        return None
    dt = float(np.median(np.diff(pose.t_s)))
    win = max(5, int(round(0.04 / dt)) | 1)
    dphi = savgol_filter(pose.phi_rad, win, 2, deriv=1, delta=dt)
    return np.interp(rec.t_s, pose.t_s, dphi)


def _segments(rec: Recording) -> IntArray:
    """A segment number per tick (-1: left out): stretches between a release and the
    next engagement (charging, and the coast of the pin wait), away from their edges."""
    t = rec.t_s
    seg = np.full(t.size, -1, dtype=np.int64)
    times = [e[0] for e in engagement_times(rec)] + [c.t_out_s for c in rec.cycles if np.isfinite(c.t_out_s)]
    edges = np.sort(np.array(times + [t[0] - 1.0, t[-1] + 1.0]))
    for j in range(edges.size - 1):
        inside = (t > edges[j] + EDGE_S) & (t < edges[j + 1] - VELOCITY_LAG_S - EDGE_S)
        seg[inside] = j
    return seg


def segment_columns(rec: Recording, lag_s: float) -> tuple[Array, Array, Array, IntArray] | None:
    """(w_R, Q = integral of i dt, W = integral of w_rel dt, segment) of the usable ticks
    of ``rec`` (integrals restarted in each segment) or None when there are none."""
    dphi = body_rate(rec)
    w_abs = rec.w_rel_rad_s + (0.0 if dphi is None else dphi)
    seg = _segments(rec)
    dt = np.diff(rec.t_s, prepend=rec.t_s[0])
    # the speed read at t_k answers the current read lag_s before: pair them
    q = np.cumsum(np.interp(rec.t_s - lag_s, rec.t_s, rec.current_A) * dt)
    wi = np.cumsum(rec.w_rel_rad_s * dt)
    keep = seg >= 0
    if not np.any(keep):
        return None
    return w_abs[keep], q[keep], wi[keep], seg[keep]


LAGS_S = np.arange(0.0, 6.01e-3, 0.5e-3)  # the lags tried [s]


def fit_drive(recs: list[Recording]) -> DriveFit | None:
    """The drive fit of ``recs`` at the lag between current and speed readings that fits
    best (a parabola through the best of LAGS_S); A's error includes what that lag's
    uncertainty (half a grid step) moves it. None without any segment."""
    fits = [f for f in (_fit_at(recs, lag) for lag in LAGS_S) if f is not None]
    if not fits:
        return None
    rms = np.array([f.rms_rad_s for f in fits])
    k = int(np.clip(np.argmin(rms), 1, len(fits) - 2)) if len(fits) >= 3 else int(np.argmin(rms))
    lag = fits[k].current_lag_s
    if 0 < k < len(fits) - 1:
        r0, r1, r2 = rms[k - 1], rms[k], rms[k + 1]
        den = r0 - 2.0 * r1 + r2
        step = LAGS_S[1] - LAGS_S[0]
        lag = lag + (0.5 * step * (r0 - r2) / den if den > 0 else 0.0)
    best = _fit_at(recs, float(lag))
    assert best is not None
    slope = (fits[min(k + 1, len(fits) - 1)].A_rad_s2_per_A - fits[max(k - 1, 0)].A_rad_s2_per_A) / (2 * (LAGS_S[1] - LAGS_S[0]))
    a_sigma = float(np.hypot(best.A_sigma, slope * 0.25 * (LAGS_S[1] - LAGS_S[0])))
    return DriveFit(best.A_rad_s2_per_A, a_sigma, best.B_per_s, best.B_sigma, best.samples, best.segments,
                    best.rms_rad_s, best.body_included, float(lag))


def _fit_at(recs: list[Recording], lag_s: float) -> DriveFit | None:
    """Linear least squares over every segment of ``recs``: w_R = c_seg + A Q - B W
    (an intercept per segment), twice, the second time without the samples beyond 4
    sigma (impacts smear the derivative of the pose). The errors count the residuals'
    correlation (an effective number of samples from their lag-1 autocorrelation)."""
    cols = [c for c in (segment_columns(r, lag_s) for r in recs) if c is not None]
    if not cols:
        return None
    w = np.concatenate([c[0] for c in cols])
    q = np.concatenate([c[1] for c in cols])
    wi = np.concatenate([c[2] for c in cols])
    ids = np.concatenate([c[3] + 100000 * i for i, c in enumerate(cols)])
    _, seg = np.unique(ids, return_inverse=True)
    keep = np.ones(w.size, dtype=bool)
    for _ in range(2):
        coef, cov, rms = _solve(w[keep], q[keep], wi[keep], seg[keep])
        resid = w - _predict(coef, q, wi, seg)
        keep = np.abs(resid) < 4.0 * max(rms, 1e-9)
    r = resid[keep]
    rho = float(np.clip(np.corrcoef(r[:-1], r[1:])[0, 1], 0.0, 0.99)) if r.size > 3 else 0.0
    inflate = np.sqrt((1.0 + rho) / (1.0 - rho))
    body_included = any(r.pose is None for r in recs)
    return DriveFit(float(coef[0]), float(np.sqrt(cov[0, 0]) * inflate), float(coef[1]),
                    float(np.sqrt(cov[1, 1]) * inflate), int(keep.sum()), int(seg.max() + 1), float(rms),
                    body_included, lag_s)


def _design(q: Array, wi: Array, seg: IntArray) -> Array:
    m = np.zeros((q.size, 2 + int(seg.max()) + 1))
    m[:, 0], m[:, 1] = q, -wi
    m[np.arange(q.size), 2 + seg] = 1.0
    return m


def _solve(w: Array, q: Array, wi: Array, seg: IntArray) -> tuple[Array, Array, float]:
    """(coefficients, covariance, residual rms) of the segment regression."""
    m = _design(q, wi, seg)
    used = np.any(m != 0.0, axis=0)
    m = m[:, used]
    coef, *_ = np.linalg.lstsq(m, w, rcond=None)
    resid = w - m @ coef
    dof = max(w.size - m.shape[1], 1)
    s2 = float(resid @ resid) / dof
    cov = s2 * np.linalg.pinv(m.T @ m)
    full = np.zeros(used.size)
    full[used] = coef
    return full, cov, float(np.sqrt(s2))


def _predict(coef: Array, q: Array, wi: Array, seg: IntArray) -> Array:
    return _design(q, wi, seg) @ coef
