"""Contact functions sigma(phi) of strictly convex shapes (paper eq. 10, Fig. 1).

sigma points from the CoM to the lowest point of the shape, in the inertial frame,
for body angle phi [rad]. For any convex shape d(sigma_y)/dphi = sigma_x and
d(sigma_x)/dphi = -sigma_y - rho, rho being the radius of curvature [m] at the
contact point; so sigma, rho and drho/dphi fix every derivative the model needs.

Kernels take a shape vector `sh` (float64): [0, R, a] off-centred disc (eq. 10),
[1, A, B, cx, cy] ellipse with semi-axes A (body x), B (body y) and the CoM at
(cx, cy) from the ellipse centre in the body frame.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

DISC = 0
ELLIPSE = 1


@njit(cache=True)
def contact(sh: npt.NDArray[np.float64], phi: float) -> tuple[float, float, float, float]:
    """Return (sigma_x, sigma_y, rho, drho_dphi) [m, m, m, m/rad] at body angle phi."""
    s = math.sin(phi)
    c = math.cos(phi)
    if sh[0] == 0.0:
        R = sh[1]
        a = sh[2]
        return -a * s, a * c - R, R, 0.0
    A2 = sh[1] * sh[1]
    B2 = sh[2] * sh[2]
    q = A2 * s * s + B2 * c * c
    rq = math.sqrt(q)
    # support point of the ellipse for the body-frame down direction (-sin, -cos)
    dx = -A2 * s / rq - sh[3]
    dy = -B2 * c / rq - sh[4]
    sx = c * dx - s * dy
    sy = s * dx + c * dy
    rho = A2 * B2 / (q * rq)
    dq = 2.0 * (A2 - B2) * s * c
    drho = -1.5 * A2 * B2 * dq / (q * q * rq)
    return sx, sy, rho, drho


class OffsetDisc:
    """Disc of radius R_m with the CoM a_m from its centre (paper eq. 10)."""

    def __init__(self, R_m: float = 0.2, a_m: float = 0.1) -> None:
        if not (R_m > 0.0 and 0.0 <= a_m < R_m):
            raise ValueError("OffsetDisc needs R_m > 0 and 0 <= a_m < R_m, got R=%r a=%r" % (R_m, a_m))
        self.R_m = float(R_m)
        self.a_m = float(a_m)
        self.vector = np.array([DISC, self.R_m, self.a_m, 0.0, 0.0])

    def rest_height_m(self) -> float:
        """CoM height at the resting posture phi = 0."""
        return self.R_m - self.a_m


class Ellipse:
    """Ellipse with semi-axes A_m, B_m; CoM at (cx_m, cy_m) from its centre (body frame)."""

    def __init__(self, A_m: float, B_m: float, cx_m: float = 0.0, cy_m: float = 0.0) -> None:
        if not (A_m > 0.0 and B_m > 0.0):
            raise ValueError("Ellipse needs positive semi-axes, got A=%r B=%r" % (A_m, B_m))
        self.vector = np.array([ELLIPSE, float(A_m), float(B_m), float(cx_m), float(cy_m)])

    def rest_height_m(self) -> float:
        """CoM height at phi = 0 (the reference posture for potential energy)."""
        return -contact(self.vector, 0.0)[1]


ReducedShape = OffsetDisc | Ellipse  # what the reduced model's functions take as ``shape``


def sigma(shape: ReducedShape, phi: float) -> tuple[float, float]:
    """Contact vector (sigma_x, sigma_y) [m] of a shape object at angle phi [rad]."""
    sx, sy, _, _ = contact(shape.vector, float(phi))
    return sx, sy
