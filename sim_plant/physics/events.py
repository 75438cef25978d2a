"""Events the kernel locates inside a step: a touchdown from flight, and its impact.

touchdown_time finds when the exact flight (constant gravity and torque) reaches the
ground; fly moves the state there; impact applies the inelastic touchdown (eq. 5 with
the Coulomb cone of contact.solve_contact) at that configuration (issue 26: the
two-step touchdown of the midpoint scheme was first order).
"""

from __future__ import annotations

from numba import njit

from .contact import solve_contact, MODE_OPEN, MODE_STICK, MODE_FALLBACK
from .layout import (Vec, geom, MIN_FLIGHT_S, PHASE_FLIGHT, PHASE_ROLL, PHASE_SLIDE, P_A, P_G, P_IR, P_IS, P_KIND,
                     P_M, P_MU, P_R, S_DPHI, S_DPHIR, S_DX, S_DY, S_FALLBACK, S_FLEW, S_FLIGHT_S, S_FORCE,
                     S_BLOCK, S_LOCKED, S_LOCKREL, S_PHASE, S_PHI, S_PHIR, S_T, S_WORK, S_X, S_Y)


@njit(cache=True)
def _flight_alpha(s: Vec, p: Vec, tau: float) -> float:
    """Body angular acceleration (rad/s^2) in flight: -tau/I_S, 0 while locked."""
    return 0.0 if s[S_LOCKED] != 0.0 else -tau / p[P_IS]


@njit(cache=True)
def _flight_gap(s: Vec, p: Vec, tab: Vec, alpha: float, t: float) -> float:
    """Ground gap (m) of the exact flight from s after t seconds."""
    phi = s[S_PHI] + t * s[S_DPHI] + 0.5 * alpha * t * t
    y = s[S_Y] + t * s[S_DY] - 0.5 * p[P_G] * t * t
    return y + geom(phi, int(p[P_KIND]), p[P_R], p[P_A], tab)[1]


@njit(cache=True)
def touchdown_time(s: Vec, p: Vec, tab: Vec, tau: float, h: float) -> float:
    """Time (s) into the next step (of h s) at which a flight touches down, or -1.0.

    Only from flight (the last step's phase), with no brake engagement possible in
    the step (block out or already locked): the flight is then exact, and its gap
    is located by the Illinois method to 1e-14 s. A step that starts at or below
    the ground while approaching it touches down at once.
    """
    if s[S_PHASE] != PHASE_FLIGHT or s[S_FORCE] != 0.0:
        return -1.0
    if s[S_BLOCK] != 0.0 and s[S_LOCKED] == 0.0:
        return -1.0
    alpha = _flight_alpha(s, p, tau)
    g0 = _flight_gap(s, p, tab, alpha, 0.0)
    if g0 <= 0.0:
        sx = geom(s[S_PHI], int(p[P_KIND]), p[P_R], p[P_A], tab)[0]
        return 0.0 if s[S_DY] + sx * s[S_DPHI] < 0.0 else -1.0
    g1 = _flight_gap(s, p, tab, alpha, h)
    if g1 > 0.0:
        return -1.0
    a, b, fa, fb = 0.0, h, g0, g1
    side = 0
    for _ in range(100):
        c = (a * fb - b * fa) / (fb - fa)
        fc = _flight_gap(s, p, tab, alpha, c)
        if fc > 0.0:
            a, fa = c, fc
            if side == 1:
                fb *= 0.5
            side = 1
        else:
            b, fb = c, fc
            if side == -1:
                fa *= 0.5
            side = -1
        if b - a < 1e-14 or fc == 0.0:
            break
    return b


@njit(cache=True)
def fly(s: Vec, p: Vec, tau: float, t: float) -> None:
    """Exact flight of t seconds (constant gravity and torque), no contact."""
    alpha = _flight_alpha(s, p, tau)
    w0, w1 = s[S_DPHI], s[S_DPHI] + alpha * t
    s[S_X] += t * s[S_DX]
    s[S_Y] += t * s[S_DY] - 0.5 * p[P_G] * t * t
    s[S_DY] -= p[P_G] * t
    s[S_PHI] += 0.5 * t * (w0 + w1)
    s[S_DPHI] = w1
    if s[S_LOCKED] != 0.0:
        s[S_PHIR] = s[S_PHI] + s[S_LOCKREL]
        s[S_DPHIR] = w1
    else:
        r0 = s[S_DPHIR]
        r1 = r0 + tau / p[P_IR] * t
        s[S_PHIR] += 0.5 * t * (r0 + r1)
        s[S_DPHIR] = r1
        s[S_WORK] += tau * 0.5 * t * (r1 - w1 + r0 - w0)
    s[S_T] += t
    s[S_FLIGHT_S] += t
    if s[S_FLIGHT_S] >= MIN_FLIGHT_S - 1e-9:
        s[S_FLEW] = 1.0


@njit(cache=True)
def impact(s: Vec, p: Vec, tab: Vec) -> tuple[float, float, int]:
    """Inelastic touchdown at the current configuration (eq. 5 with Coulomb friction).

    Newton's impact law with restitution 0 (vN+ >= 0) and the friction cone of
    solve_contact, applied at the touchdown geometry; y is then put on the ground.
    Returns the normal and tangential impulses (N s) and the contact mode.
    """
    m = p[P_M]
    locked = s[S_LOCKED] != 0.0
    Iphi = p[P_IS] + p[P_IR] if locked else p[P_IS]
    sx, sy, _ = geom(s[S_PHI], int(p[P_KIND]), p[P_R], p[P_A], tab)
    w = s[S_DPHI]
    vN = s[S_DY] + sx * w
    vT = s[S_DX] - sy * w
    im = 1.0 / m
    iI = 1.0 / Iphi
    LN, LT, mode = solve_contact(vN, vT, im + sx * sx * iI, -sx * sy * iI, im + sy * sy * iI, p[P_MU])
    s[S_DX] += LT * im
    s[S_DY] += LN * im
    w += (sx * LN - sy * LT) * iI
    s[S_DPHI] = w
    if locked:
        s[S_DPHIR] = w
    s[S_Y] = -sy
    return LN, LT, mode


@njit(cache=True)
def set_phase(s: Vec, mode: int) -> None:
    """S_PHASE (and the fallback count) from a contact mode."""
    if mode == MODE_OPEN:
        s[S_PHASE] = PHASE_FLIGHT
    elif mode == MODE_STICK:
        s[S_PHASE] = PHASE_ROLL
    else:
        s[S_PHASE] = PHASE_SLIDE
        if mode == MODE_FALLBACK:
            s[S_FALLBACK] += 1.0
