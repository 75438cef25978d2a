"""Exact single-contact Coulomb problem at velocity (impulse) level.

Unknowns: normal impulse LN >= 0 and tangential impulse LT (N s). With the
Delassus matrix A = W^T M^-1 W (2x2, positive definite) and the free contact
velocities (vN includes the gap bias, so vN+ >= 0 means "no penetration at
the end of the step"):

    vN+ = vN + ANN LN + ANT LT,   vT+ = vT + ANT LN + ATT LT
    0 <= LN  _|_  vN+ >= 0,  |LT| <= mu LN,  |LT| < mu LN => vT+ = 0,
    vT+ != 0 => LT = -mu LN sign(vT+)

In 2-D the cone has two edges, so the complementarity problem has four
cases (open, stick, slide +, slide -); each is one small linear solve and a
sign check. No iteration.
"""

from __future__ import annotations

from numba import njit

MODE_OPEN = 0
MODE_STICK = 1
MODE_SLIDE = 2
MODE_FALLBACK = 3   # no case consistent (should not happen for A > 0): frictionless


@njit(cache=True)
def solve_contact(vN: float, vT: float, ANN: float, ANT: float, ATT: float, mu: float) -> tuple[float, float, int]:
    """Return (LN, LT, mode) for the single-contact problem above."""
    return solve_contact_2(vN, vT, ANN, ANT, ANT, ATT, mu)


@njit(cache=True)
def solve_contact_2(vN: float, vT: float, ANN: float, ANT: float, ATN: float, ATT: float,
                    mu: float) -> tuple[float, float, int]:
    """solve_contact with A not symmetric: vN+ = vN + ANN LN + ANT LT, vT+ = vT + ATN LN + ATT LT.

    The kernel's rolling step measures the velocities at the end-of-step geometry and
    applies the impulses at the midpoint's (A = J_end M^-1 J_mid^T, near symmetric).
    """
    if vN >= 0.0:
        return 0.0, 0.0, MODE_OPEN
    det = ANN * ATT - ANT * ATN
    LN = (vT * ANT - vN * ATT) / det
    LT = (vN * ATN - vT * ANN) / det
    if LN >= 0.0 and abs(LT) <= mu * LN:
        return LN, LT, MODE_STICK
    # slip with velocity sign s: friction on its cone edge, LT = -s mu LN
    for k in range(2):
        s = 1.0 if k == 0 else -1.0
        den = ANN - s * mu * ANT
        if den > 0.0:
            LN = -vN / den
            vTp = vT + (ATN - s * mu * ATT) * LN
            if s * vTp >= 0.0:
                return LN, -s * mu * LN, MODE_SLIDE
    return -vN / ANN, 0.0, MODE_FALLBACK
