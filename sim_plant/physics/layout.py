"""State and parameter layout of the kernels and the contact geometry of a shape.

Indices S_* of the state vector, P_* of the parameter vector, PHASE_*; geom gives the
contact point of a disc or a tabulated curve (sim_plant.physics.shapes). Re-exported
by sim_plant.physics.kernel, where the callers find them.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
import numpy.typing as npt
from numba import njit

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
S_ENG_X = 27      # last engagement: x (m) at it
S_ENG_PHI = 28    #   body angle (rad) at it
S_ENG_DPHI = 29   #   body rate (rad/s) just before it
N_STATE = 30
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


__all__ = [
    "TWO_PI", "S_T", "S_X", "S_Y", "S_PHI", "S_PHIR", "S_DX", "S_DY", "S_DPHI", "S_DPHIR",
    "S_BLOCK", "S_LOCKED", "S_LOCKREL", "S_PHASE", "S_FN", "S_FT", "S_WORK", "S_FALLBACK",
    "S_FORCE", "S_ENG_T", "S_ENG_DZ", "S_ENG_W", "S_ENG_IDEAL", "S_ENG_BRAKE", "S_PHASE_MASK",
    "S_FLIGHT_S", "S_FLEW", "S_ENG_FLEW", "S_ENG_X", "S_ENG_PHI", "S_ENG_DPHI", "N_STATE",
    "MIN_FLIGHT_S", "PHASE_FLIGHT", "PHASE_ROLL", "PHASE_SLIDE", "P_M", "P_IS", "P_IR", "P_G",
    "P_MU", "P_DT", "P_KIND", "P_R", "P_A", "P_NPINS", "P_PINPHASE", "N_PARAM", "ENG_FIELDS", "Vec",
    "KernelShape", "geom", "geom_vec",
]
