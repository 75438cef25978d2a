"""The rules both models share: a brake that fails to lift off, and when torque resumes.

The paper (section II-B/C) defines the touchdown impact by eq. 5,

    u+ = (I - M^-1 J_C^T (J_C M^-1 J_C^T)^-1 J_C) u-            (5)

("which defines the transition behaviour from unconstrained to constrained equations
of motion in terms of velocity"), and the take-off condition of a brake impulse dzeta
by eq. 6,

    e_y^T J_C u+ = e_y^T J_C M^-1 dzeta + e_y^T J_C u- > 0        (6)

("the impulsive force applied to the system is causing the ground contact point to
have a velocity component which is pointing away from the ground"). The brake itself
is the inelastic pin-block collision of eqs. 8-9 (angular momentum of body and
flywheel kept). Section II-C then starts "a new cycle by applying the constant torque
T" at the touchdown impact. The paper says nothing about a brake for which eq. 6
fails: its impulse pushes the contact point into the ground, so the ground answers
with an impulse in the same instant.

**Failed brake (FAILED_LOCKED, the default of both models).** An ideal locking brake
whose impulse pushes into the ground: brake and ground impulses act together, the
flywheel and the body end locked (one rate w+), the contact point at rest (no slip,
eq. 4 with E = 0), and, the ground impulse acting at the contact point C, the angular
momentum of body + flywheel about C is kept:

    I_S dphi- + I_R dphi_R- + m (sigma_y vx- - sigma_x vy-)
        = (I_S + I_R + m |sigma|^2) w+,     v+ = (sigma_y, -sigma_x) w+

(locked_impact_rate). This is what the full model's time step does (kernel.step: the
locked pair is solved together with the contact impulse). Afterwards the brake is
released (the relative speed is zero) and the body rolls on at w+.

**The sequential reading (FAILED_SEQUENTIAL, an option of the reduced model).** The
paper's eq. 5 uses the body's M = diag(m, m, I_S), the flywheel being outside its
reduced model; applying eqs. 8-9 to the free body and then eq. 5 to the body alone
leaves the flywheel at its post-brake speed, the brake unlocked with relative speed
(dphi+ - dphi_R+) != 0 and part of the stored impulse still in the flywheel, and
treats the ground impulse as the touchdown that restarts the torque at once. This
was the reduced model's rule before issue 26; kept for comparison, not as the default.

**Torque resume (torque_resumes).** Mode RESUME_PAUSE: pause_s after the brake (the
robot's firmware, flight_pause_ms). Mode RESUME_TOUCHDOWN (the paper's controller):
at the first touchdown after a flight that started after the brake; if no flight has
started when pause_s has passed (a failed brake: there is no touchdown to wait for),
at pause_s. Both models and the sweeps use this one function.
"""

from __future__ import annotations

from numba import njit

RESUME_PAUSE = 0
RESUME_TOUCHDOWN = 1
RESUME_NAMES = {"pause": RESUME_PAUSE, "touchdown": RESUME_TOUCHDOWN}

FAILED_LOCKED = 0
FAILED_SEQUENTIAL = 1
FAILED_BRAKE_NAMES = {"locked": FAILED_LOCKED, "sequential": FAILED_SEQUENTIAL}


@njit(cache=True)
def takes_off(sx: float, vN_before: float, dzeta: float, m: float, Is: float) -> bool:
    """Eq. 6 for the brake impulse dzeta (N m s, about the CoM) acting on the body.

    sx: horizontal component (m) of sigma, CoM to contact point; vN_before: vertical
    velocity (m/s) of the contact point before (0 while rolling). With M = diag(m, m,
    I_S) and J_C's vertical row (0, 1, sigma_x), e_y^T J_C M^-1 dzeta = sx dzeta / I_S.
    m is unused (a pure moment moves no mass) and kept for the signature's symmetry.
    """
    return vN_before + sx * dzeta / Is > 0.0


@njit(cache=True)
def locked_impact_rate(m: float, Is: float, Ir: float, sx: float, sy: float, vx: float, vy: float,
                       dphi: float, dphiR: float) -> float:
    """Common rate w+ (rad/s) of body and flywheel after a failed brake (FAILED_LOCKED).

    m (kg) moves with the body, Is/Ir (kg m^2) about the CoM / the axle, (sx, sy) (m)
    from the CoM to the contact point, (vx, vy) (m/s) CoM velocity, dphi/dphiR (rad/s)
    before. Angular momentum about the contact point is kept; the CoM velocity after
    is (sy, -sx) w+.
    """
    L = Is * dphi + Ir * dphiR + m * (sy * vx - sx * vy)
    return L / (Is + Ir + m * (sx * sx + sy * sy))


@njit(cache=True)
def torque_resumes(mode: int, since_brake_s: float, pause_s: float, flew: bool, in_flight: bool) -> bool:
    """True when the torque resumes, since_brake_s (s) after the last brake.

    since_brake_s and pause_s may both be given in steps instead (the sweeps do). flew: a flight has started since the brake; in_flight: the body is in flight now.
    See the module docstring (one rule for the reduced model, the full model and the
    sweeps).
    """
    if mode == RESUME_TOUCHDOWN and flew:
        return not in_flight
    return since_brake_s >= pause_s
