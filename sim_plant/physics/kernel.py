"""Numba core: one time step of body + flywheel + single ground contact + brake.

Scheme (Moreau midpoint time-stepping, velocity-level contact), per step
of h seconds:
  0. contact geometry at the midpoint q + h/2 u;
  1. free velocities from gravity and motor torque (+tau flywheel, -tau body);
  2. brake: if the block is in and a pin crosses it during this step, the
     flywheel and body collide inelastically: the step continues on the locked
     pair (inertia I_S + I_R, torque internal) so the engagement impulse and
     the contact impulse are solved together;
  3. contact: exact enumeration (contact.solve_contact_2). In contact the
     velocities after must meet the constraint at the end-of-step geometry
     (phi0 + h w) while the impulse acts along the midpoint's: second order
     while rolling. From flight the normal condition lets an open gap close
     exactly at the end of the step;
  4. positions from the mean of old and new velocities (exact in flight); a
     closed contact is projected vertically onto the ground, keeping y on it
     to round-off.
Events are located inside the step (step_h, issue 26): an ideal engagement
(S_FORCE) at the step's start with its ground impulse at the start
configuration (the failed brake of sim_plant.physics.rules); a touchdown at its
time (exact flight to it, the impact at the touchdown geometry, the rest of the
step in contact); the batch's charge limit where it is reached (charge_step).
Accuracy (disc, Table I, tests/test_physics_contact.py): second order in h.
Rocking from phi = 0.6 rad, h = 2e-4 s: max |phi - eq. 15| = 4.4e-7 rad in
2 s (was 5.0e-4 with the midpoint constraint), a quarter at h/2; energy within
2e-7 J of 0.24 J. Constant torque 0.1 N m from rest: 1.2e-8 rad in 0.5 s. The
ground gap stays 0 to round-off while in contact.
All arrays are float64; state layout is given by the S_* indices.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from .contact import solve_contact, solve_contact_2, MODE_OPEN
from .events import fly, impact, set_phase, touchdown_time
from .layout import *  # noqa: F401,F403  (the layout and geometry, found here by the callers)
from .layout import (Vec, KernelShape, geom, TWO_PI, MIN_FLIGHT_S, PHASE_FLIGHT, P_A, P_DT, P_G, P_IR, P_IS,
                     P_KIND, P_M, P_MU, P_NPINS, P_PINPHASE, P_R, N_PARAM, S_BLOCK, S_DPHI, S_DPHIR,
                     S_DX, S_DY, S_ENG_BRAKE, S_ENG_DZ, S_ENG_FLEW, S_ENG_IDEAL, S_ENG_T, S_ENG_W, S_ENG_X,
                     S_ENG_PHI, S_ENG_DPHI,
                     S_FLEW, S_FLIGHT_S, S_FN, S_FORCE, S_FT, S_LOCKED, S_LOCKREL, S_PHASE, S_PHASE_MASK,
                     S_PHI, S_PHIR, S_T, S_WORK, S_X, S_Y)

if TYPE_CHECKING:
    from .params import RobotParams


@njit(cache=True)
def step(s: Vec, p: Vec, tab: Vec, tau: float) -> int:
    """Advance state s by one step p[P_DT] with motor torque tau (N m).

    Returns 1 when the brake engaged in this step (details in S_ENG_*), else 0.
    """
    return step_h(s, p, tab, tau, tau, p[P_DT])


@njit(cache=True)
def step_h(s: Vec, p: Vec, tab: Vec, tau: float, tau_td: float, h: float) -> int:
    """Advance s by h seconds with torque tau (N m), tau_td after a touchdown in it.

    Events inside the step are located, the rest is one Moreau substep: an ideal
    engagement (S_FORCE) happens at the step's start (engage_at_once: the exchange
    and, if it pushes into the ground, the ground impulse, at the start configuration);
    a touchdown from flight at its time (touchdown_time: exact flight to it, the
    impact there, then the rest of the step in contact with tau_td, so a controller
    that resumes at touchdown resumes at its time). Returns 1 if the brake engaged.
    """
    if s[S_FORCE] != 0.0 and s[S_LOCKED] == 0.0:
        return engage_at_once(s, p, tab, tau, h)
    return _step_touchdown(s, p, tab, tau, tau_td, h)


@njit(cache=True)
def _step_touchdown(s: Vec, p: Vec, tab: Vec, tau: float, tau_td: float, h: float) -> int:
    """step_h without the ideal engagement: the touchdown located, else one substep."""
    t_td = touchdown_time(s, p, tab, tau, h)
    if t_td < 0.0:
        return substep(s, p, tab, tau, h)
    fly(s, p, tau, t_td)
    LN, LT, mode = impact(s, p, tab)
    rest = h - t_td
    engaged = 0
    if rest > 1e-9 * h:
        engaged = substep(s, p, tab, tau_td, rest)
        LN += s[S_FN] * rest
        LT += s[S_FT] * rest
    else:
        s[S_T] += rest
        set_phase(s, mode)
        s[S_FLIGHT_S] = 0.0
    s[S_FN] = LN / h
    s[S_FT] = LT / h
    return engaged


@njit(cache=True)
def engage_at_once(s: Vec, p: Vec, tab: Vec, tau: float, h: float) -> int:
    """Ideal brake at the start of the step, then the rest of the step (h s) locked.

    The pin-block collision keeps the pair's angular momentum (eqs. 8-9); in contact,
    if the exchange pushes the contact point into the ground (eq. 6 fails) the ground
    impulse acts in the same instant on the locked pair (impact): the failed brake of
    sim_plant.physics.rules (locked_impact_rate at no slip). Returns 1.
    """
    Is = p[P_IS]
    Ir = p[P_IR]
    dphi = s[S_DPHI]
    dphiR = s[S_DPHIR]
    w = (Is * dphi + Ir * dphiR) / (Is + Ir)
    s[S_DPHI] = w
    s[S_DPHIR] = w
    s[S_LOCKED] = 1.0
    s[S_LOCKREL] = s[S_PHIR] - s[S_PHI]
    s[S_FORCE] = 0.0
    LN = 0.0
    LT = 0.0
    if s[S_PHASE] != PHASE_FLIGHT:
        LN, LT, _ = impact(s, p, tab)
    t_eng = s[S_T]
    s[S_ENG_X] = s[S_X]
    s[S_ENG_PHI] = s[S_PHI]
    s[S_ENG_DPHI] = dphi
    s[S_ENG_FLEW] = s[S_FLEW]
    s[S_FLEW] = 0.0
    _step_touchdown(s, p, tab, tau, tau, h)
    s[S_FN] += LN / h
    s[S_FT] += LT / h
    s[S_ENG_T] = t_eng
    s[S_ENG_W] = dphiR - dphi
    s[S_ENG_IDEAL] = Is * Ir / (Is + Ir) * (dphiR - dphi)
    s[S_ENG_DZ] = Is * (s[S_DPHI] - dphi)
    s[S_ENG_BRAKE] = Ir * (dphiR + h * tau / Ir - s[S_DPHI])
    return 1


@njit(cache=True)
def charge_step(s: Vec, p: Vec, tab: Vec, tau: float, i_red: float, dz_lim: float, scratch: Vec) -> int:
    """One step p[P_DT] of charging with torque tau (N m) to the ideal impulse dz_lim (N m s).

    i_red = I_S I_R / (I_S + I_R). When i_red w_rel reaches dz_lim inside the step,
    the step is split there (linear in w_rel: second order) and the ideal brake
    engages at that time, the torque off for the rest (the paper's controller).
    scratch: a spare state vector. Returns 1 when the brake engaged.
    """
    h = p[P_DT]
    rel0 = i_red * (s[S_DPHIR] - s[S_DPHI])
    if rel0 >= dz_lim:
        s[S_BLOCK] = 1.0
        s[S_FORCE] = 1.0
        return step_h(s, p, tab, 0.0, 0.0, h)
    scratch[:] = s
    engaged = step_h(s, p, tab, tau, tau, h)
    rel1 = i_red * (s[S_DPHIR] - s[S_DPHI])
    if rel1 < dz_lim or engaged:
        return engaged
    f = (dz_lim - rel0) / (rel1 - rel0)
    s[:] = scratch
    if f * h > 1e-9 * h:
        step_h(s, p, tab, tau, tau, f * h)
    s[S_BLOCK] = 1.0
    s[S_FORCE] = 1.0
    return step_h(s, p, tab, 0.0, 0.0, h - f * h)


@njit(cache=True)
def substep(s: Vec, p: Vec, tab: Vec, tau: float, h: float) -> int:
    """One Moreau midpoint step of h seconds (the scheme of the module docstring).

    Returns 1 when the brake engaged in it (details in S_ENG_*), else 0.
    """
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
    im = 1.0 / m
    iI = 1.0 / Iphi
    if s[S_PHASE] == PHASE_FLIGHT:
        vN = vy + sx * w
        if gap > 0.0:
            vN += gap / hh
        vT = vx - sy * w
        LN, LT, mode = solve_contact(vN, vT, im + sx * sx * iI, -sx * sy * iI,
                                     im + sy * sy * iI, p[P_MU])
    else:
        # in contact: the velocities must meet the constraint at the end of the
        # step (geometry at phi0 + h w, w the free rate), the impulse acts at the
        # midpoint's: second order while rolling (the midpoint alone is first)
        sxe, sye, _ = geom(phi0 + h * w, kind, R, a, tab)
        vN = vy + sxe * w
        vT = vx - sye * w
        LN, LT, mode = solve_contact_2(vN, vT, im + sxe * sx * iI, -sxe * sy * iI,
                                       -sye * sx * iI, im + sye * sy * iI, p[P_MU])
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
    set_phase(s, mode)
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
        s[S_ENG_X] = s[S_X]
        s[S_ENG_PHI] = phi0
        s[S_ENG_DPHI] = dphi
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
