"""Foot shapes: the off-centred disc and general strictly convex curves.

A shape is used through its support geometry in the world frame: for a body
angle phi (rad) the lowest point of the foot is at sigma(phi) = (sx, sy) (m)
from the CoM (paper eq. 10 for the disc). For a support point the envelope
theorem gives d(sy)/dphi = sx, and d(sx)/dphi = -sy - rho with rho (m) the
radius of curvature at the contact, so three periodic functions of phi,
tabulated once, are all the kernel needs for any strictly convex foot.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
Curve = Callable[[Any], tuple[Any, Any]]  # theta_rad (float or array) -> (x_m, y_m), like it

KIND_DISC = 0
KIND_TABLE = 1

TWO_PI = 2.0 * math.pi


class ShapeError(ValueError):
    """The foot curve is unusable (not closed, not strictly convex, CoM outside, ...)."""


class Disc:
    """Disc of radius R_m whose centre is a_m above the CoM at phi = 0 (eq. 10)."""
    kind = KIND_DISC

    def __init__(self, R_m: float = 0.2, a_m: float = 0.1) -> None:
        for name, v in (("R_m", R_m), ("a_m", a_m)):
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ShapeError("%s must be a finite number, got %r" % (name, v))
        if R_m <= 0.0:
            raise ShapeError("R_m must be > 0, got %r" % (R_m,))
        if not 0.0 <= a_m < R_m:
            raise ShapeError("a_m must satisfy 0 <= a_m < R_m (CoM inside the disc), "
                             "got a_m=%r R_m=%r" % (a_m, R_m))
        self.R_m = float(R_m)
        self.a_m = float(a_m)
        self.table = np.zeros((3, 2))  # unused by the analytic path
        self.rest_angle_rad = 0.0
        self.rest_height_m = self.R_m - self.a_m

    def kernel_params(self) -> tuple[int, float, float]:
        return KIND_DISC, self.R_m, self.a_m

    def sigma(self, phi_rad: npt.ArrayLike) -> tuple[Any, Any]:
        """(sx, sy) in m, CoM to contact point, eq. (10); floats or arrays like ``phi_rad``."""
        phi = np.asarray(phi_rad, dtype=float)
        return -self.a_m * np.sin(phi), self.a_m * np.cos(phi) - self.R_m

    def dsigma_x(self, phi_rad: npt.ArrayLike) -> Any:
        """d(sx)/dphi in m/rad."""
        return -self.a_m * np.cos(np.asarray(phi_rad, dtype=float))

    def __repr__(self):
        return "Disc(R_m=%g, a_m=%g)" % (self.R_m, self.a_m)


class CurveShape:
    """Any closed strictly convex curve theta -> (x_m, y_m) in the body frame (from the CoM).

    The curve is sampled densely (n_check points) to verify strict convexity
    (curvature of one sign, bounded away from zero, turning once) and that the
    CoM is inside; the downward support point is found per table angle by
    Newton on d.s'(theta) = 0, tabulated on n_table body angles and
    Hermite-interpolated in the kernel.
    """
    kind = KIND_TABLE

    def __init__(self, curve: Curve, n_table: int = 4096, n_check: int = 4096, name: str = "curve") -> None:
        if not callable(curve):
            raise ShapeError("curve must be a callable theta_rad -> (x_m, y_m)")
        if int(n_table) < 64 or int(n_check) < 64:
            raise ShapeError("n_table and n_check must be >= 64")
        self.name = name
        self._curve = curve
        self._sign = 1.0
        th = np.linspace(0.0, TWO_PI, int(n_check), endpoint=False)
        p0 = self._eval(np.array([0.0, TWO_PI]))
        scale = float(np.max(np.hypot(*self._eval(th))))
        if not math.isfinite(scale) or scale <= 0.0:
            raise ShapeError("%s: curve points must be finite and not all at the CoM" % name)
        if math.hypot(p0[0][0] - p0[0][1], p0[1][0] - p0[1][1]) > 1e-9 * scale:
            raise ShapeError("%s: curve is not closed: s(0) != s(2*pi)" % name)
        self._check_convex(th, scale)
        self._build_table(int(n_table), scale)

    # -- sampling -----------------------------------------------------------------
    def _eval(self, theta):
        """Points (x, y) arrays for an array of parameters (orientation made CCW)."""
        t = self._sign * theta
        try:
            x, y = self._curve(t)
            x = np.broadcast_to(np.asarray(x, dtype=float), t.shape)
            y = np.broadcast_to(np.asarray(y, dtype=float), t.shape)
        except Exception:  # the callable may be scalar-only
            pts = [self._curve(float(v)) for v in t]
            x = np.array([float(q[0]) for q in pts])
            y = np.array([float(q[1]) for q in pts])
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            raise ShapeError("%s: curve returned a non-finite point" % self.name)
        return x, y

    def _derivs(self, theta, step=1e-3):
        """Point, first and second parameter derivatives by central differences."""
        xm, ym = self._eval(theta - step)
        x0, y0 = self._eval(theta)
        xp, yp = self._eval(theta + step)
        d1 = ((xp - xm) / (2 * step), (yp - ym) / (2 * step))
        d2 = ((xp - 2 * x0 + xm) / step ** 2, (yp - 2 * y0 + ym) / step ** 2)
        return (x0, y0), d1, d2

    def _check_convex(self, th, scale):
        (x, y), (dx, dy), (ddx, ddy) = self._derivs(th)
        speed = np.hypot(dx, dy)
        if np.min(speed) <= 1e-9 * scale:
            raise ShapeError("%s: curve has a stationary point (|s'| = 0)" % self.name)
        kappa = (dx * ddy - dy * ddx) / speed ** 3  # 1/m
        if np.mean(kappa) < 0.0:
            self._sign = -1.0  # clockwise parameterisation: flip it
            kappa = -kappa[::-1]
            th_bad = -th[::-1]
        else:
            th_bad = th
        k_min = 1e-6 / scale
        i = int(np.argmin(kappa))
        if kappa[i] <= k_min:
            raise ShapeError(
                "%s: shape is not strictly convex: curvature %.3g 1/m at theta=%.4f rad "
                "(needs s^T s'' < 0 / one curvature sign everywhere, no straight or "
                "concave parts)" % (self.name, self._sign * kappa[i], th_bad[i] % TWO_PI))
        (x, y), (dx, dy), _ = self._derivs(th)
        tang = np.unwrap(np.arctan2(dy, dx))
        turn = tang[-1] - tang[0] + _wrap(tang[0] - tang[-1])
        if abs(turn - TWO_PI) > 0.1:
            raise ShapeError("%s: curve turns %.3f rad, not once (2*pi): self-"
                             "intersecting or multiply wound" % (self.name, turn))
        wind = np.unwrap(np.arctan2(y, x))
        winding = wind[-1] - wind[0] + _wrap(wind[0] - wind[-1])
        if abs(winding - TWO_PI) > 0.1:
            raise ShapeError("%s: the CoM (origin) is not inside the curve" % self.name)

    def _build_table(self, n, scale):
        phi = np.arange(n) * (TWO_PI / n)
        # body-frame direction of the world downward vector
        ux, uy = -np.sin(phi), -np.cos(phi)
        th = np.linspace(0.0, TWO_PI, 4 * n, endpoint=False)
        px, py = self._eval(th)
        # coarse support index by a monotone sweep (the outward normal turns with theta)
        (_, _), (dx, dy), _ = self._derivs(th)
        psi = np.unwrap(np.arctan2(-dx, dy))  # outward normal angle of a CCW curve
        target = np.arctan2(uy, ux)
        target = psi[0] + np.mod(target - psi[0], TWO_PI)
        idx = np.searchsorted(psi, target) % len(th)
        t = th[idx].copy()
        for _ in range(6):  # Newton on f(t) = u.s'(t) = 0, f' = u.s''(t) < 0 at the max
            _, (dx, dy), (ddx, ddy) = self._derivs(t)
            f = ux * dx + uy * dy
            fp = ux * ddx + uy * ddy
            t = t - f / np.where(fp < 0.0, fp, -1.0)
        (x, y), (dx, dy), (ddx, ddy) = self._derivs(t)
        if np.max(np.abs(ux * dx + uy * dy)) > 1e-9 * scale:
            raise ShapeError("%s: support point search did not converge" % self.name)
        speed = np.hypot(dx, dy)
        rho = speed ** 3 / (dx * ddy - dy * ddx)
        c, s = np.cos(phi), np.sin(phi)
        sx = c * x - s * y
        sy = s * x + c * y
        if np.max(sy) >= 0.0:
            raise ShapeError("%s: the CoM is not strictly inside the shape" % self.name)
        self.table = np.ascontiguousarray(np.vstack([-sy, sx, -sy - rho]))
        i = int(np.argmin(-sy))
        # parabolic refinement of the minimum of the CoM height H(phi) = -sy
        hm, h0, hp = -sy[i - 1], -sy[i], -sy[(i + 1) % n]
        den = hm - 2 * h0 + hp
        off = 0.5 * (hm - hp) / den if den > 0 else 0.0
        self.rest_angle_rad = float(_wrap(phi[i] + off * TWO_PI / n))
        self.rest_height_m = float(-self.sigma(self.rest_angle_rad)[1])

    # -- geometry (same interpolation as the kernel) ------------------------------
    def kernel_params(self) -> tuple[int, float, float]:
        return KIND_TABLE, 0.0, 0.0

    def _geom(self, phi_rad):
        from .kernel import geom_vec
        phi = np.asarray(phi_rad, dtype=float)
        g = geom_vec(np.ascontiguousarray(phi.ravel()), self.table)
        return [row.reshape(phi.shape) if phi.ndim else float(row[0]) for row in g]

    def sigma(self, phi_rad: npt.ArrayLike) -> tuple[Any, Any]:
        """(sx, sy) in m, CoM to the downward support point, for body angle phi_rad
        (floats for a scalar angle, else arrays of its shape)."""
        g = self._geom(phi_rad)
        return g[0], g[1]

    def dsigma_x(self, phi_rad: npt.ArrayLike) -> Any:
        """d(sx)/dphi in m/rad (= -sy - radius of curvature at the contact)."""
        return self._geom(phi_rad)[2]

    def __repr__(self):
        return "CurveShape(%s)" % self.name


class Ellipse(CurveShape):
    """Ellipse with semi-axes semi_x_m (body x) and semi_y_m (body y), centre at
    offset_m = (ox, oy) from the CoM in the body frame."""

    def __init__(self, semi_x_m: float, semi_y_m: float, offset_m: tuple[float, float] = (0.0, 0.0),
                 n_table: int = 4096) -> None:
        for name, v in (("semi_x_m", semi_x_m), ("semi_y_m", semi_y_m)):
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ShapeError("%s must be a finite number > 0, got %r" % (name, v))
        ox, oy = float(offset_m[0]), float(offset_m[1])
        A, B = float(semi_x_m), float(semi_y_m)
        if (ox / A) ** 2 + (oy / B) ** 2 >= 1.0:
            raise ShapeError("Ellipse: the CoM must be inside (offset too large)")
        self.semi_x_m, self.semi_y_m, self.offset_m = A, B, (ox, oy)

        def curve(t):
            return ox + A * np.cos(t), oy + B * np.sin(t)
        CurveShape.__init__(self, curve, n_table=n_table,
                            name="ellipse %gx%g" % (A, B))

    def __repr__(self):
        return "Ellipse(%g, %g, offset_m=%r)" % (self.semi_x_m, self.semi_y_m, self.offset_m)


Shape = Disc | CurveShape  # a foot: what Plant, simulate_batch and the kernels' packers take


def _wrap(a):
    """Angle wrapped to [-pi, pi)."""
    return (np.asarray(a) + math.pi) % TWO_PI - math.pi
