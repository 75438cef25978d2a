"""Numba core: one time step of body + flywheel + single ground contact + brake.

Scheme (Moreau midpoint time-stepping, velocity-level contact), per step
of h seconds:
  0. contact geometry at the midpoint q + h/2 u;
  1. free velocities from gravity and motor torque (+tau flywheel, -tau body);
  2. brake: if the block is in and a pin crosses it during this step (or an
     ideal engagement is forced), the flywheel and body collide inelastically:
     the step continues on the locked pair (inertia I_S + I_R, torque internal)
     so the engagement impulse and the contact impulse are solved together;
  3. contact: exact enumeration (contact.solve_contact); the normal
     condition is inelastic (vN+ >= 0) once the midpoint gap is closed and
     lets an open gap close exactly at the end of the step;
  4. positions from the mean of old and new velocities (exact in flight); a
     closed contact is projected vertically onto the ground, keeping y on it
     to round-off.
Accuracy (disc, Table I, tests/test_physics_contact.py): first order in h.
Rocking from phi = 0.6 rad, h = 2e-4 s: max |phi - eq. 15| = 5.0e-4 rad in
2 s, halving with h; energy lost ~1.1e-4 J/s of 0.24 J (the inelastic
velocity projection; never gained). Constant torque 0.1 N m from rest:
4.8e-7 rad in 0.5 s. The ground gap stays 0 to round-off while in contact.
All arrays are float64; state layout is given by the S_* indices.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Protocol

import numpy as np
import numpy.typing as npt
from numba import njit

from .contact import solve_contact, MODE_OPEN, MODE_STICK, MODE_FALLBACK

if TYPE_CHECKING:
    from .params import RobotParams

Vec = npt.NDArray[np.float64]  # a state s (N_STATE), parameters p (N_PARAM), a shape table


class KernelShape(Protocol):
    """What the kernels take of a foot (sim_plant.physics.shapes, which imports this module)."""

    def kernel_params(self) -> tuple[int, float, float]: ...

TWO_PI = 2.0 * math.pi

# state vector layout
S_T = 0
S_X = 1
S_Y = 2
S_PHI = 3
S_PHIR = 4
S_DX = 5
S_DY = 6
S_DPHI = 7
S_DPHIR = 8
S_BLOCK = 9       # 1.0 while the brake block is inserted
S_LOCKED = 10     # 1.0 while a pin rests on the block (relative angle locked)
S_LOCKREL = 11    # locked relative angle phi_R - phi (rad)
S_PHASE = 12      # PHASE_* of the last step
S_FN = 13         # normal contact force of the last step (N)
S_FT = 14         # tangential contact force of the last step (N)
S_WORK = 15       # cumulative motor work (J)
S_FALLBACK = 16   # count of contact steps with no consistent case
S_FORCE = 17      # 1.0: engage at once in the next step (ideal brake)
S_ENG_T = 18      # last engagement: time (s)
S_ENG_DZ = 19     #   I_S (dphi+ - dphi-) over the engagement step (N m s)
S_ENG_W = 20      #   relative speed before (rad/s)
S_ENG_IDEAL = 21  #   I_S I_R/(I_S+I_R) w_rel before (N m s)
S_ENG_BRAKE = 22  #   angular impulse of the pin on the flywheel (N m s)
S_PHASE_MASK = 23  # bit (1 << PHASE_*) for every phase seen in the last advance
S_FLIGHT_S = 24   # duration of the current flight (s), 0 in contact
S_FLEW = 25       # 1.0 once a flight of MIN_FLIGHT_S happened since the last engagement
S_ENG_FLEW = 26   # last engagement: S_FLEW just before it (the previous hop flew)
N_STATE = 27
MIN_FLIGHT_S = 1e-3  # a hop: a flight at least this long (sim_plant.physics.metrics)

PHASE_FLIGHT = 0
PHASE_ROLL = 1
PHASE_SLIDE = 2

# parameter vector layout
P_M = 0
P_IS = 1
P_IR = 2
P_G = 3
P_MU = 4
P_DT = 5
P_KIND = 6
P_R = 7
P_A = 8
P_NPINS = 9
P_PINPHASE = 10
N_PARAM = 12

ENG_FIELDS = 6  # t, dzeta_body, w_rel_before, dzeta_ideal, brake_impulse, previous_flew


@njit(cache=True)
def geom(phi: float, kind: int, R: float, a: float, tab: Vec) -> tuple[float, float, float]:
    """Contact geometry (sx, sy, dsx/dphi) in m for body angle phi (rad)."""
    if kind == 0:
        sn = math.sin(phi)
        cs = math.cos(phi)
        return -a * sn, a * cs - R, -a * cs
    n = tab.shape[1]
    d = TWO_PI / n
    u = phi / d
    fu = math.floor(u)
    t = u - fu
    i = int(fu) % n
    j = i + 1
    if j == n:
        j = 0
    t2 = t * t
    t3 = t2 * t
    h00 = 2.0 * t3 - 3.0 * t2 + 1.0
    h10 = t3 - 2.0 * t2 + t
    h01 = 3.0 * t2 - 2.0 * t3
    h11 = t3 - t2
    # row 0: H = -sy with H' = -sx; row 1: sx with sx' = row 2
    H = (h00 * tab[0, i] - h10 * d * tab[1, i]
         + h01 * tab[0, j] - h11 * d * tab[1, j])
    sx = (h00 * tab[1, i] + h10 * d * tab[2, i]
          + h01 * tab[1, j] + h11 * d * tab[2, j])
    dsx = (1.0 - t) * tab[2, i] + t * tab[2, j]
    return sx, -H, dsx


@njit(cache=True)
def geom_vec(phi: Vec, tab: Vec) -> Vec:
    """Vectorised table geometry for Python callers: rows sx, sy, dsx."""
    out = np.empty((3, phi.shape[0]))
    for k in range(phi.shape[0]):
        sx, sy, dsx = geom(phi[k], 1, 0.0, 0.0, tab)
        out[0, k] = sx
        out[1, k] = sy
        out[2, k] = dsx
    return out


@njit(cache=True)
def step(s: Vec, p: Vec, tab: Vec, tau: float) -> int:
    """Advance state s by one step p[P_DT] with motor torque tau (N m).

    Returns 1 when the brake engaged in this step (details in S_ENG_*), else 0.
    """
    h = p[P_DT]
    m = p[P_M]
    Is = p[P_IS]
    Ir = p[P_IR]
    kind = int(p[P_KIND])
    R = p[P_R]
    a = p[P_A]
    phi0 = s[S_PHI]
    dphi = s[S_DPHI]
    dphiR = s[S_DPHIR]
    hh = 0.5 * h
    # Moreau midpoint: contact geometry at q + h/2 u
    phi = phi0 + hh * dphi
    sx, sy, _ = geom(phi, kind, R, a, tab)
    gap = s[S_Y] + hh * s[S_DY] + sy

    vx = s[S_DX]
    vy = s[S_DY] - h * p[P_G]
    engaged = 0
    wR_free = 0.0
    rel_before = 0.0
    t_eng = 0.0
    if s[S_LOCKED] != 0.0:
        Iphi = Is + Ir
        w = (Is * dphi + Ir * dphiR) / Iphi
        wR = w
    else:
        Iphi = Is
        w = dphi - h * tau / Is
        wR = dphiR + h * tau / Ir
        if s[S_BLOCK] != 0.0:
            th0 = s[S_PHIR] - phi0
            th1 = th0 + hh * (wR - w + dphiR - dphi)
            hit = False
            pin = th0
            if s[S_FORCE] != 0.0:
                hit = True
            else:
                pitch = TWO_PI / p[P_NPINS]
                c = p[P_PINPHASE]
                k0 = math.floor((th0 - c) / pitch)
                k1 = math.floor((th1 - c) / pitch)
                if k1 > k0:
                    hit = True
                    pin = c + (k0 + 1.0) * pitch
                elif k1 < k0:
                    hit = True
                    pin = c + k0 * pitch
            if hit:
                frac = 0.0
                if th1 != th0:
                    frac = (pin - th0) / (th1 - th0)
                t_eng = s[S_T] + frac * h
                rel_before = dphiR - dphi
                wR_free = wR
                # inelastic pin-block collision: angular momentum of the pair kept
                Iphi = Is + Ir
                w = (Is * w + Ir * wR) / Iphi
                wR = w
                s[S_LOCKED] = 1.0
                s[S_LOCKREL] = pin
                s[S_FORCE] = 0.0
                engaged = 1
    locked = s[S_LOCKED] != 0.0

    # contact, eps = 0: an open midpoint gap may be closed exactly by the end
    # of the step (gap + h/2 vN+ >= 0); a closed one only allows vN+ >= 0
    # (a negative gap must not become a bounce). The curvature residual and
    # the half-step overshoot are removed by the projection below (a
    # curvature bias term here doubled the energy drift, so it is left out).
    vN = vy + sx * w
    if gap > 0.0:
        vN += gap / hh
    vT = vx - sy * w
    im = 1.0 / m
    iI = 1.0 / Iphi
    LN, LT, mode = solve_contact(vN, vT, im + sx * sx * iI, -sx * sy * iI,
                                 im + sy * sy * iI, p[P_MU])
    vx += LT * im
    vy += LN * im
    w += (sx * LN - sy * LT) * iI

    s[S_X] += hh * (s[S_DX] + vx)
    s[S_Y] += hh * (s[S_DY] + vy)
    s[S_PHI] = phi0 + hh * (dphi + w)
    s[S_DX] = vx
    s[S_DY] = vy
    if locked:
        s[S_PHIR] = s[S_PHI] + s[S_LOCKREL]
        s[S_DPHIR] = w
    else:
        s[S_PHIR] += hh * (dphiR + wR)
        s[S_DPHIR] = wR
        s[S_WORK] += tau * hh * (wR - w + dphiR - dphi)
    s[S_DPHI] = w
    if mode != MODE_OPEN:
        s[S_Y] = -geom(s[S_PHI], kind, R, a, tab)[1]
        if mode == MODE_STICK:
            s[S_PHASE] = PHASE_ROLL
        else:
            s[S_PHASE] = PHASE_SLIDE
            if mode == MODE_FALLBACK:
                s[S_FALLBACK] += 1.0
    else:
        s[S_PHASE] = PHASE_FLIGHT
    s[S_FN] = LN / h
    s[S_FT] = LT / h
    s[S_T] += h
    if engaged:
        s[S_ENG_FLEW] = s[S_FLEW]
        s[S_FLEW] = 0.0
    if mode == MODE_OPEN:
        s[S_FLIGHT_S] += h
        if s[S_FLIGHT_S] >= MIN_FLIGHT_S - 1e-9:
            s[S_FLEW] = 1.0
    else:
        s[S_FLIGHT_S] = 0.0
    if engaged:
        s[S_ENG_T] = t_eng
        s[S_ENG_W] = rel_before
        s[S_ENG_IDEAL] = Is * Ir / (Is + Ir) * rel_before
        s[S_ENG_DZ] = Is * (w - dphi)
        s[S_ENG_BRAKE] = Ir * (wR_free - w)
    return engaged


@njit(cache=True)
def advance(s: Vec, p: Vec, tab: Vec, tau: float, nsteps: int, eng: Vec) -> int:
    """nsteps steps at constant torque; engagements copied into eng rows.

    Returns the number of engagements, or -1 if the state became non-finite.
    """
    ne = 0
    mask = 0
    for k in range(nsteps):
        engaged = step(s, p, tab, tau)
        mask |= 1 << int(s[S_PHASE])
        if engaged:
            if ne < eng.shape[0]:
                eng[ne, 0] = s[S_ENG_T]
                eng[ne, 1] = s[S_ENG_DZ]
                eng[ne, 2] = s[S_ENG_W]
                eng[ne, 3] = s[S_ENG_IDEAL]
                eng[ne, 4] = s[S_ENG_BRAKE]
                eng[ne, 5] = s[S_ENG_FLEW]
            ne += 1
    s[S_PHASE_MASK] = mask
    for i in range(S_PHASE):
        if not math.isfinite(s[i]):
            return -1
    return ne


def pack_params(params: RobotParams, shape: KernelShape, dt_s: float) -> Vec:
    """Parameter vector for the kernels from RobotParams, a shape and dt (s)."""
    kind, R, a = shape.kernel_params()
    p = np.zeros(N_PARAM)
    p[P_M] = params.m_kg
    p[P_IS] = params.I_S_kgm2
    p[P_IR] = params.I_R_kgm2
    p[P_G] = params.g_m_s2
    p[P_MU] = params.mu
    p[P_DT] = dt_s
    p[P_KIND] = kind
    p[P_R] = R
    p[P_A] = a
    p[P_NPINS] = params.n_pins
    p[P_PINPHASE] = params.pin_phase_rad
    return p
