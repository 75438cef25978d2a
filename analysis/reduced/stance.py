"""Stance dynamics under the rolling constraint, brake and touchdown impacts.

Parameter vector P = [m, I_S, I_R, g] (see params.Params.as_array). The torque
T [Nm] accelerates the flywheel; the body gets the reaction -T, so with the
paper's signs (eq. 15, +T in the numerator) positive T rolls the body forward
(phi decreasing, x increasing).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

from analysis.reduced.params import Params
from analysis.reduced.shapes import contact
from sim_plant.physics import rules as R

Vec = npt.NDArray[np.float64]  # a shape vector ``sh`` or the parameter vector ``P``


@njit(cache=True)
def stance_terms(sh: Vec, P: Vec, phi: float, dphi: float, T: float) -> tuple[float, float, float, float]:
    """Angular acceleration [rad/s^2] in stance and its partials.

    Returns (ddphi, d ddphi/d phi, d ddphi/d dphi, d ddphi/d T). From the
    Lagrangian of the constrained body: J(phi) ddphi + J'/2 dphi^2 - m g sigma_x = -T
    with J = I_S + m |sigma|^2 (eq. 15 for the disc).
    """
    m = P[0]
    I = P[1]
    g = P[3]
    sx, sy, rho, drho = contact(sh, phi)
    dsx = -sy - rho
    ddsx = -sx - drho
    J = I + m * (sx * sx + sy * sy)
    dJ = 2.0 * m * (sx * dsx + sy * sx)
    ddJ = 2.0 * m * (dsx * dsx + sx * ddsx + sx * sx + sy * dsx)
    num = T + 0.5 * dJ * dphi * dphi - m * g * sx
    acc = -num / J
    a_phi = -(0.5 * ddJ * dphi * dphi - m * g * dsx) / J + num * dJ / (J * J)
    a_dphi = -dJ * dphi / J
    a_T = -1.0 / J
    return acc, a_phi, a_dphi, a_T


@njit(cache=True)
def normal_force(sh: Vec, P: Vec, phi: float, dphi: float, T: float) -> float:
    """Ground normal force [N] while rolling (lambda_N of eq. 3); < 0 means lift-off."""
    m = P[0]
    g = P[3]
    sx, sy, rho, drho = contact(sh, phi)
    dsx = -sy - rho
    acc = stance_terms(sh, P, phi, dphi, T)[0]
    # y = -sigma_y(phi)  =>  ddy = -dsx dphi^2 - sx ddphi
    return m * (g - dsx * dphi * dphi - sx * acc)


@njit(cache=True)
def touchdown_rate(sh: Vec, P: Vec, phi: float, vx: float, vy: float, dphi: float) -> float:
    """Post-impact body rate [rad/s] of the no-slip inelastic touchdown (eq. 5).

    Eq. 5 with M = diag(m, m, I_S) conserves the angular momentum about the contact
    point, I_S dphi - m (sigma_x vy - sigma_y vx) = J dphi+; the CoM velocity after
    is (sigma_y, -sigma_x) dphi+.
    """
    m = P[0]
    I = P[1]
    sx, sy, rho, drho = contact(sh, phi)
    J = I + m * (sx * sx + sy * sy)
    return (I * dphi + m * (sy * vx - sx * vy)) / J


@njit(cache=True)
def brake(P: Vec, dphi: float, w_fly: float) -> tuple[float, float]:
    """Brake momentum exchange (eqs. 8-9): returns (common rate [rad/s], impulse [Nms])."""
    I = P[1]
    IR = P[2]
    w_post = (I * dphi + IR * w_fly) / (I + IR)
    return w_post, I * (w_post - dphi)


@njit(cache=True)
def brake_event(sh: Vec, P: Vec, mode: int, s: Vec, failed: int) -> tuple[float, bool, bool]:
    """Apply a brake to s = [x, y, phi, vx, vy, w, wR] in place (mode 0 stance, 1 flight).

    failed: sim_plant.physics.rules.FAILED_LOCKED or FAILED_SEQUENTIAL, the rule when
    eq. 6 fails in stance.

    Returns (dzeta [Nms] of eqs. 8-9, took_off, failed_at_once): took_off when the
    body flies after it (eq. 6 in stance, always in flight); failed_at_once when the
    sequential rule (R.FAILED_SEQUENTIAL) treated the ground impulse as a touchdown.
    """
    w_old = s[5]
    w_new, dzeta = brake(P, w_old, s[6])
    if mode == 1:
        s[5] = w_new
        s[6] = w_new
        return dzeta, True, False
    sx, sy, rho, drho = contact(sh, s[2])
    if R.takes_off(sx, 0.0, dzeta, P[0], P[1]):
        s[5] = w_new
        s[6] = w_new
        return dzeta, True, False
    if failed == R.FAILED_SEQUENTIAL:
        s[5] = touchdown_rate(sh, P, s[2], s[3], s[4], w_new)
        s[6] = w_new
    else:
        w = R.locked_impact_rate(P[0], P[1], P[2], sx, sy, s[3], s[4], w_old, s[6])
        s[5] = w
        s[6] = w
    s[3] = sy * s[5]
    s[4] = -sx * s[5]
    return dzeta, False, failed == R.FAILED_SEQUENTIAL


def impulse_from_relative_speed_Nms(params: Params, w_rel_rad_s: float) -> float:
    """Impulse [Nms] that a brake transfers at relative flywheel speed w_rel [rad/s] (eqs. 8-9)."""
    return params.k_Nms_per_rad_s * w_rel_rad_s


@njit(cache=True)
def takeoff_ok(sh: Vec, phi: float, dzeta: float) -> bool:
    """Eq. 6 for a rolling body: the brake impulse lifts the contact point iff sigma_x dzeta > 0."""
    sx = contact(sh, phi)[0]
    return sx * dzeta > 0.0


@njit(cache=True)
def potential_J(sh: Vec, P: Vec, phi: float) -> float:
    """Potential energy [J] in stance relative to the posture phi = 0."""
    return P[0] * P[3] * (contact(sh, 0.0)[1] - contact(sh, phi)[1])


@njit(cache=True)
def kinetic_J(sh: Vec, P: Vec, phi: float, dphi: float) -> float:
    """Body kinetic energy [J] while rolling, J(phi) dphi^2 / 2."""
    sx, sy, rho, drho = contact(sh, phi)
    J = P[1] + P[0] * (sx * sx + sy * sy)
    return 0.5 * J * dphi * dphi


@njit(cache=True)
def rate_for_energy(sh: Vec, P: Vec, phi: float, E_J: float) -> float:
    """Forward (negative) rolling rate [rad/s] with take-off energy E_J, or NaN below the posture's need."""
    Ek = E_J - potential_J(sh, P, phi)
    if not (Ek > 0.0):
        return math.nan
    sx, sy, rho, drho = contact(sh, phi)
    J = P[1] + P[0] * (sx * sx + sy * sy)
    return -math.sqrt(2.0 * Ek / J)
