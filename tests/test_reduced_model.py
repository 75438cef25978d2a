"""Reduced model: brake, stance equations, touchdown, flight, shapes."""
import math

import numpy as np
import pytest

from analysis.reduced.flight import flight_time_s, gap_m
from analysis.reduced.params import TABLE_I, Params
from analysis.reduced.shapes import Ellipse, OffsetDisc, contact
from analysis.reduced.stance import (
    brake, impulse_from_relative_speed_Nms, normal_force, rate_for_energy, stance_terms, takeoff_ok,
    touchdown_rate,
)

P = TABLE_I.as_array()
DISC = OffsetDisc(0.2, 0.1)
ELL = Ellipse(0.15, 0.05, 0.01, -0.02)


def test_brake_impulse_eq8_9_numbers():
    # 58 rad/s relative flywheel speed with Table I inertias -> 0.058 Nms
    assert impulse_from_relative_speed_Nms(TABLE_I, 58.0) == pytest.approx(0.058, rel=1e-12)
    w_post, dz = brake(P, -2.0, 56.0)
    assert dz == pytest.approx(0.058, rel=1e-12)
    # angular momentum of body + flywheel is conserved by the brake (eq. 8)
    assert TABLE_I.I_S_kgm2 * w_post + TABLE_I.I_R_kgm2 * w_post == pytest.approx(
        TABLE_I.I_S_kgm2 * -2.0 + TABLE_I.I_R_kgm2 * 56.0, rel=1e-12)
    # eq. 9: dz = I_S (dphi+ - dphi-)
    assert dz == pytest.approx(TABLE_I.I_S_kgm2 * (w_post + 2.0), rel=1e-12)


def _eq15(phi, dphi, T, p=TABLE_I, R=0.2, a=0.1):
    m = p.m_kg
    return -(T + m * p.g_m_per_s2 * a * math.sin(phi) + m * a * R * dphi ** 2 * math.sin(phi)) / (
        m * R * R + m * a * a + p.I_S_kgm2 - 2 * m * R * a * math.cos(phi))


def _constrained(sig, dsig, phi, dphi, T, p=TABLE_I):
    """Eqs. 1-3 with M = diag(m, m, I_S), F = (0, -m g, -T) (reaction torque on the body)."""
    m, I, g = p.m_kg, p.I_S_kgm2, p.g_m_per_s2
    sx, sy = sig(phi)
    dsx, dsy = dsig(phi)
    M = np.diag([m, m, I])
    Jc = np.array([[1.0, 0.0, -sy], [0.0, 1.0, sx]])
    F = np.array([0.0, -m * g, -T])
    xi = np.array([-dsy * dphi ** 2, dsx * dphi ** 2])  # dJc/dt u
    Mi = np.linalg.inv(M)
    lam = -np.linalg.solve(Jc @ Mi @ Jc.T, Jc @ Mi @ F + xi)
    du = Mi @ (F + Jc.T @ lam)
    return du, lam


def _fd(f, h=1e-6):
    return lambda phi: tuple((np.array(f(phi + h)) - np.array(f(phi - h))) / (2 * h))


@pytest.mark.parametrize("seed", range(5))
def test_eq15_matches_constrained_formulation_disc(seed):
    rng = np.random.default_rng(seed)
    sig = lambda ph: (-0.1 * math.sin(ph), 0.1 * math.cos(ph) - 0.2)  # eq. 10
    dsig = lambda ph: (-0.1 * math.cos(ph), -0.1 * math.sin(ph))
    for _ in range(20):
        phi, dphi, T = rng.uniform(-math.pi, math.pi), rng.uniform(-15, 15), rng.uniform(-0.5, 0.5)
        du, lam = _constrained(sig, dsig, phi, dphi, T)
        assert du[2] == pytest.approx(_eq15(phi, dphi, T), rel=1e-10, abs=1e-10)
        assert stance_terms(DISC.vector, P, phi, dphi, T)[0] == pytest.approx(du[2], rel=1e-10, abs=1e-10)
        assert normal_force(DISC.vector, P, phi, dphi, T) == pytest.approx(lam[1], rel=1e-9, abs=1e-9)


def test_general_shape_matches_constrained_formulation_ellipse():
    rng = np.random.default_rng(7)
    sig = lambda ph: contact(ELL.vector, ph)[:2]
    dsig = _fd(sig)
    for _ in range(30):
        phi, dphi, T = rng.uniform(-math.pi, math.pi), rng.uniform(-10, 10), rng.uniform(-0.5, 0.5)
        du, lam = _constrained(sig, dsig, phi, dphi, T)
        assert stance_terms(ELL.vector, P, phi, dphi, T)[0] == pytest.approx(du[2], rel=1e-6, abs=1e-6)
        assert normal_force(ELL.vector, P, phi, dphi, T) == pytest.approx(lam[1], rel=1e-6, abs=1e-6)


def test_contact_function_identities_and_disc_as_ellipse():
    # d sigma_y / d phi = sigma_x and d sigma_x / d phi = -sigma_y - rho for any convex shape
    for sh in (DISC.vector, ELL.vector):
        for phi in np.linspace(-3, 3, 13):
            sx, sy, rho, drho = contact(sh, phi)
            h = 1e-6
            dsx = (contact(sh, phi + h)[0] - contact(sh, phi - h)[0]) / (2 * h)
            dsy = (contact(sh, phi + h)[1] - contact(sh, phi - h)[1]) / (2 * h)
            drho_fd = (contact(sh, phi + h)[2] - contact(sh, phi - h)[2]) / (2 * h)
            assert dsy == pytest.approx(sx, abs=1e-8)
            assert dsx == pytest.approx(-sy - rho, abs=1e-8)
            assert drho == pytest.approx(drho_fd, abs=1e-6)
            assert rho > 0.0
    circle = Ellipse(0.2, 0.2, 0.0, -0.1)
    for phi in np.linspace(-3, 3, 7):
        assert np.allclose(contact(circle.vector, phi), contact(DISC.vector, phi), atol=1e-14)


def test_touchdown_projection_eq5_removes_contact_velocity():
    rng = np.random.default_rng(3)
    m, I = TABLE_I.m_kg, TABLE_I.I_S_kgm2
    M = np.diag([m, m, I])
    for sh in (DISC.vector, ELL.vector):
        for _ in range(20):
            phi = rng.uniform(-2, 2)
            u = rng.uniform(-2, 2, 3)
            sx, sy = contact(sh, phi)[:2]
            Jc = np.array([[1.0, 0.0, -sy], [0.0, 1.0, sx]])
            Mi = np.linalg.inv(M)
            u_post = (np.eye(3) - Mi @ Jc.T @ np.linalg.inv(Jc @ Mi @ Jc.T) @ Jc) @ u
            assert np.allclose(Jc @ u_post, 0.0, atol=1e-12)
            assert np.linalg.norm(Jc @ u) > 1e-6  # the test really removes something
            assert touchdown_rate(sh, P, phi, u[0], u[1], u[2]) == pytest.approx(u_post[2], rel=1e-10, abs=1e-12)


def test_takeoff_condition_eq6():
    # the disc lifts off under a positive impulse only when sigma_x > 0, i.e. phi < 0
    assert takeoff_ok(DISC.vector, -0.3, 0.05)
    assert not takeoff_ok(DISC.vector, 0.3, 0.05)
    assert not takeoff_ok(DISC.vector, -0.3, -0.05)


def test_flight_time_solves_eq12():
    phi0, dphi0, dz = -0.3, -3.0, 0.05
    sx, sy = contact(DISC.vector, phi0)[:2]
    y0, vy0, w = -sy, -sx * dphi0, dphi0 + dz / TABLE_I.I_S_kgm2
    t = flight_time_s(DISC.vector, 9.81, y0, vy0, phi0, w)
    assert t > 0.0
    assert gap_m(DISC.vector, 9.81, y0, vy0, phi0, w, t) == pytest.approx(0.0, abs=1e-12)
    # the body is airborne in between
    for tt in np.linspace(1e-4, t - 1e-4, 50):
        assert gap_m(DISC.vector, 9.81, y0, vy0, phi0, w, tt) > 0.0
    # paper's eq. 12 literally
    assert y0 + vy0 * t - 0.5 * 9.81 * t * t + 0.1 * math.cos(phi0 + w * t) - 0.2 == pytest.approx(0.0, abs=1e-12)


def test_rate_for_energy():
    phi = -0.4
    E = 0.3
    w = rate_for_energy(DISC.vector, P, phi, E)
    J = TABLE_I.I_S_kgm2 + TABLE_I.m_kg * (0.2 ** 2 + 0.1 ** 2 - 2 * 0.2 * 0.1 * math.cos(phi))
    Ep = TABLE_I.m_kg * 9.81 * 0.1 * (1 - math.cos(phi))
    assert w < 0
    assert 0.5 * J * w * w + Ep == pytest.approx(E, rel=1e-12)
    assert math.isnan(rate_for_energy(DISC.vector, P, phi, 0.5 * Ep))


def test_shape_validation():
    with pytest.raises(ValueError, match="OffsetDisc"):
        OffsetDisc(0.2, 0.3)
    with pytest.raises(ValueError, match="Ellipse"):
        Ellipse(-1.0, 0.1)
    assert Params().m_kg == pytest.approx(1.405)
