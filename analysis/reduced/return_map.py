"""Return map at the pre-take-off Poincare section z = (phi_TO, dphi_TO).

One cycle (torque resumes at touchdown, the paper's analytic model): brake
impulse dzeta (eq. 11), ballistic flight (eqs. 12-14), no-slip touchdown (eq. 5),
stance with constant torque T (eq. 15) until the transferred impulse would reach
dzeta again (eqs. 8-9). Forward sensitivities with respect to
p = (phi0, dphi0, T, dzeta) are carried through every phase: the variational
equations of the stance (appendix eq. 27) with the impulse-limit stopping
condition (the time-domain form of eqs. 29-31: the final state is corrected by
f * dt_B/dp), and the implicit flight-time derivatives (eqs. 32-34).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import njit

from analysis.reduced.flight import flight_time_s, gap_rate
from analysis.reduced.shapes import contact
from analysis.reduced.stance import Vec, normal_force, stance_terms

if TYPE_CHECKING:
    from analysis.reduced.params import Params
    from analysis.reduced.shapes import ReducedShape

# status codes shared with the analysis
OK = 0
ENERGY_BELOW_POSTURE = 1
NO_TAKEOFF = 2
NO_TOUCHDOWN = 3
NO_BRAKE = 4
NO_CONVERGENCE = 5
BRAKE_AT_TOUCHDOWN = 6
NONPHYSICAL = 7
REASONS = {
    OK: "ok",
    ENERGY_BELOW_POSTURE: "take-off energy below what the posture needs",
    NO_TAKEOFF: "no take-off (eq. 6 fails)",
    NO_TOUCHDOWN: "no touchdown within the flight limit",
    NO_BRAKE: "impulse limit not reached within the stance limit",
    NO_CONVERGENCE: "Newton did not converge",
    BRAKE_AT_TOUCHDOWN: "impulse limit already exceeded at touchdown",
    NONPHYSICAL: "solution has T <= 0 or dzeta <= 0",
}

STANCE_DT_S = 2e-3
STANCE_MAX_S = 3.0
NDIAG = 8  # t_flight, t_stance, phi_TD, dphi_TD+, min lambda_N, phi1, dphi1, flywheel rate at take-off


@njit(cache=True)
def _rhs(sh, P, T, y, dy):
    acc, a_phi, a_dphi, a_T = stance_terms(sh, P, y[0], y[1], T)
    dy[0] = y[1]
    dy[1] = acc
    for j in range(4):
        dy[2 + j] = y[6 + j]
        dy[6 + j] = a_phi * y[2 + j] + a_dphi * y[6 + j]
    dy[8] += a_T  # d/dT column of d(dphi)/dp


@njit(cache=True)
def _rk4(sh, P, T, y, h, out, k1, k2, k3, k4, tmp):
    _rhs(sh, P, T, y, k1)
    for i in range(10):
        tmp[i] = y[i] + 0.5 * h * k1[i]
    _rhs(sh, P, T, tmp, k2)
    for i in range(10):
        tmp[i] = y[i] + 0.5 * h * k2[i]
    _rhs(sh, P, T, tmp, k3)
    for i in range(10):
        tmp[i] = y[i] + h * k3[i]
    _rhs(sh, P, T, tmp, k4)
    for i in range(10):
        out[i] = y[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(cache=True)
def cycle(sh: Vec, P: Vec, phi0: float, dphi0: float, T: float, dz: float, h: float, jac: Vec, diag: Vec) -> int:
    """One take-off-to-take-off cycle; returns a status code.

    jac (2x4) receives d(phi1, dphi1)/d(phi0, dphi0, T, dzeta); diag (NDIAG)
    receives the phase times [s], touchdown state, minimum normal force [N]
    and the mapped state z1 = diag[5:7].
    """
    m = P[0]
    I = P[1]
    IR = P[2]
    g = P[3]
    k = I * IR / (I + IR)
    for i in range(NDIAG):
        diag[i] = math.nan
    sx0, sy0, rho0, drho0 = contact(sh, phi0)
    if not (sx0 * dz > 0.0):
        return NO_TAKEOFF
    dsx0 = -sy0 - rho0
    e0 = np.zeros(4)
    e0[0] = 1.0
    # take-off (eq. 11): the CoM velocity is the rolling one, the rate jumps by dz / I_S
    y0 = -sy0
    vx0 = sy0 * dphi0
    vy0 = -sx0 * dphi0
    w = dphi0 + dz / I
    d_y0 = np.zeros(4)
    d_vx0 = np.zeros(4)
    d_vy0 = np.zeros(4)
    d_w = np.zeros(4)
    d_y0[0] = -sx0
    d_vx0[0] = sx0 * dphi0
    d_vx0[1] = sy0
    d_vy0[0] = -dsx0 * dphi0
    d_vy0[1] = -sx0
    d_w[1] = 1.0
    d_w[3] = 1.0 / I
    # flight (eq. 12): implicit flight time and its derivatives (eqs. 32-34)
    tF = flight_time_s(sh, g, y0, vy0, phi0, w)
    if tF < 0.0:
        return NO_TOUCHDOWN
    phiT = phi0 + w * tF
    sxT, syT, rhoT, drhoT = contact(sh, phiT)
    Gt = gap_rate(sh, g, vy0, phi0, w, tF)
    d_tF = np.zeros(4)
    for j in range(4):
        Gp = d_y0[j] + tF * d_vy0[j] + sxT * (e0[j] + tF * d_w[j])
        d_tF[j] = -Gp / Gt
    d_phiT = np.zeros(4)
    for j in range(4):
        d_phiT[j] = e0[j] + w * d_tF[j] + tF * d_w[j]
    vyT = vy0 - g * tF
    # touchdown (eq. 5)
    J = I + m * (sxT * sxT + syT * syT)
    num = I * w + m * (syT * vx0 - sxT * vyT)
    wT = num / J
    dsxT = -syT - rhoT
    y = np.zeros(10)
    y[0] = phiT
    y[1] = wT
    for j in range(4):
        dvyT = d_vy0[j] - g * d_tF[j]
        dnum = I * d_w[j] + m * (sxT * d_phiT[j] * vx0 + syT * d_vx0[j]
                                 - dsxT * d_phiT[j] * vyT - sxT * dvyT)
        dJ = 2.0 * m * (sxT * dsxT + syT * sxT) * d_phiT[j]
        y[2 + j] = d_phiT[j]
        y[6 + j] = (dnum - wT * dJ) / J
    diag[0] = tF
    diag[2] = phiT
    diag[3] = wT
    # stance: flywheel rate wR(t) = w + T t / I_R; brake when k (wR - dphi) = dz
    if k * (w - wT) - dz >= 0.0:
        return BRAKE_AT_TOUCHDOWN
    ynew = np.zeros(10)
    k1 = np.zeros(10)
    k2 = np.zeros(10)
    k3 = np.zeros(10)
    k4 = np.zeros(10)
    tmp = np.zeros(10)
    t = 0.0
    lam_min = normal_force(sh, P, y[0], y[1], T)
    found = False
    while t < STANCE_MAX_S:
        _rk4(sh, P, T, y, h, ynew, k1, k2, k3, k4, tmp)
        S1 = k * (w + T * (t + h) / IR - ynew[1]) - dz
        if S1 >= 0.0:
            S0 = k * (w + T * t / IR - y[1]) - dz
            hs = h * S0 / (S0 - S1)
            for _ in range(8):
                _rk4(sh, P, T, y, hs, ynew, k1, k2, k3, k4, tmp)
                S = k * (w + T * (t + hs) / IR - ynew[1]) - dz
                acc = stance_terms(sh, P, ynew[0], ynew[1], T)[0]
                Sd = k * (T / IR - acc)
                step = S / Sd
                hs -= step
                if abs(step) < 1e-14:
                    break
            _rk4(sh, P, T, y, hs, ynew, k1, k2, k3, k4, tmp)
            t += hs
            found = True
            break
        lam = normal_force(sh, P, ynew[0], ynew[1], T)
        if lam < lam_min:
            lam_min = lam
        for i in range(10):
            y[i] = ynew[i]
        t += h
    if not found:
        return NO_BRAKE
    lam = normal_force(sh, P, ynew[0], ynew[1], T)
    if lam < lam_min:
        lam_min = lam
    acc = stance_terms(sh, P, ynew[0], ynew[1], T)[0]
    Sd = k * (T / IR - acc)
    # stopping condition S(t, p) = 0: dt_B/dp = -(dS/dp at fixed t) / dS/dt
    for j in range(4):
        dS = k * (d_w[j] - ynew[6 + j]) - (1.0 if j == 3 else 0.0)
        if j == 2:
            dS += k * t / IR
        dtB = -dS / Sd
        jac[0, j] = ynew[2 + j] + ynew[1] * dtB
        jac[1, j] = ynew[6 + j] + acc * dtB
    diag[1] = t
    diag[4] = lam_min
    diag[5] = ynew[0]
    diag[6] = ynew[1]
    diag[7] = w + T * t / IR
    return OK


def return_map(phi0: float, dphi0: float, T_Nm: float, dzeta_Nms: float, shape: ReducedShape | None = None,
               params: Params | None = None, dt_s: float = STANCE_DT_S) -> dict[str, Any]:
    """Python entry: one cycle from the pre-take-off state; returns a dict.

    Keys: status, reason, z1 (phi [rad], dphi [rad/s]), jac (2x4, d z1 / d(phi0, dphi0, T, dzeta)),
    flight_s, stance_s, phi_td_rad, dphi_td_rad_s, min_normal_force_N, flywheel_rad_s.
    """
    from analysis.reduced.params import TABLE_I
    from analysis.reduced.shapes import OffsetDisc

    sh = (shape or OffsetDisc()).vector
    P = (params or TABLE_I).as_array()
    jac = np.full((2, 4), np.nan)
    diag = np.full(NDIAG, np.nan)
    st = cycle(sh, P, float(phi0), float(dphi0), float(T_Nm), float(dzeta_Nms), float(dt_s), jac, diag)
    return {
        "status": int(st), "reason": REASONS[int(st)], "z1": diag[5:7].copy(), "jac": jac,
        "flight_s": diag[0], "stance_s": diag[1], "phi_td_rad": diag[2], "dphi_td_rad_s": diag[3],
        "min_normal_force_N": diag[4], "flywheel_rad_s": diag[7],
    }
