"""Friction the no-slip touchdown of eq. 5 demands, per fixed point (issue 12).

Eq. 5 (epsilon = 0, no slip) stops the contact point in one impulse Lambda = m (v+ - v-)
on the CoM. With Coulomb friction it is feasible only if |Lambda_T| <= mu Lambda_N:
the demand |Lambda_T / Lambda_N| at the touchdown of each fixed point's cycle says
where the paper's reduced model and the frictional full model (mu = 1) must part.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from analysis.reduced.params import TABLE_I, Params
from analysis.reduced.shapes import OffsetDisc, ReducedShape, contact


def touchdown_friction_demand(res: Mapping[str, Any], shape: ReducedShape | None = None,
                              params: Params | None = None) -> npt.NDArray[np.float64]:
    """|Lambda_T / Lambda_N| of eq. 5's touchdown for every point of a fixed-point grid
    result (analysis.fixed_points); NaN where there is no fixed point or Lambda_N <= 0."""
    sh = (shape or OffsetDisc()).vector
    P = (params or TABLE_I).as_array()
    m, g = P[0], P[3]
    phi0 = np.asarray(res["phi_rad"], dtype=float)
    dphi0 = np.asarray(res["dphi0_rad_s"], dtype=float)
    tF = np.asarray(res["flight_s"], dtype=float)
    ok = np.isfinite(res["T_Nm"]) & np.isfinite(tF)
    out = np.full(phi0.shape, np.nan)
    for idx in zip(*np.nonzero(ok)):
        p0, w0, t = phi0[idx], dphi0[idx], tF[idx]
        sx0, sy0 = contact(sh, p0)[:2]
        vx, vy = sy0 * w0, -sx0 * w0 - g * t         # take-off CoM velocity is the rolling one (eq. 11)
        w = w0 + res["dzeta_Nms"][idx] / P[1]
        phiT = p0 + w * t
        sxT, syT = contact(sh, phiT)[:2]
        J = P[1] + m * (sxT * sxT + syT * syT)
        wT = (P[1] * w + m * (syT * vx - sxT * vy)) / J  # eq. 5 (analysis.reduced.stance)
        LT = m * (syT * wT - vx)
        LN = m * (-sxT * wT - vy)
        if LN > 0.0:
            out[idx] = abs(LT) / LN
    return out


def demand_summary(demand: npt.ArrayLike, T_Nm: npt.ArrayLike, mu: float = 1.0) -> dict[str, Any]:
    """Counts and medians of the demand (a ratio): all fixed points, flywheel torque T <= 0.3 Nm
    and T > 0.6 Nm."""
    d = np.asarray(demand).ravel()
    T = np.asarray(T_Nm).ravel()
    ok = np.isfinite(d)

    def part(sel):
        sel = sel & ok
        return {"n": int(sel.sum()), "median": float(np.median(d[sel])) if sel.any() else None,
                "share_infeasible": float(np.mean(d[sel] > mu)) if sel.any() else None}
    return {"mu": mu, "all": part(np.ones_like(ok)), "flywheel_torque_le_0.3Nm": part(T <= 0.3),
            "flywheel_torque_gt_0.6Nm": part(T > 0.6)}
