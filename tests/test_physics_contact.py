"""Contact dynamics of the full plant: rest, rolling (eq. 15), touchdown (eq. 5),
energy, convergence in dt, slip and ballistic flight."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sim_plant.physics import Plant, PlantInputError, RobotParams

P = RobotParams()
M, G, A, R, IS, IR = P.m_kg, P.g_m_s2, P.a_m, P.R_m, P.I_S_kgm2, P.I_R_kgm2


def eq15_phi(T_Nm, phi0, t_eval):
    """Paper eq. (15): stance ODE of the off-centred disc, tau on the flywheel."""
    def rhs(t, z):
        num = T_Nm + M * G * A * math.sin(z[0]) + M * A * R * z[1] ** 2 * math.sin(z[0])
        return [z[1], -num / (M * R * R + M * A * A + IS - 2 * M * R * A * math.cos(z[0]))]
    sol = solve_ivp(rhs, (0.0, t_eval[-1]), [phi0, 0.0], t_eval=t_eval, rtol=1e-11, atol=1e-12)
    return sol.y[0]


def run_rolling(T_Nm, phi0, dur_s, dt_s, sample_s=0.01):
    pl = Plant(dt_s=dt_s, state={"phi": phi0})
    out = {"phi": [], "gap": [], "phase": set(), "roll_inv": [], "E": [], "t": []}
    for _ in range(int(round(dur_s / sample_s))):
        pl.advance(sample_s, T_Nm)
        out["t"].append(pl.t_s)
        out["phi"].append(pl.phi)
        out["gap"].append(pl.gap_m)
        out["phase"].add(pl.phase)
        out["roll_inv"].append(pl.x - A * math.sin(pl.phi) + R * pl.phi)
        out["E"].append(pl.energy_J() - pl.motor_work_J)
    return pl, {k: (np.array(v) if k != "phase" else v) for k, v in out.items()}


def test_rest_stays_at_rest_with_weight_on_the_ground():
    pl = Plant()
    assert pl.y == pytest.approx(R - A) and pl.phi == 0.0
    pl.advance(1.0, 0.0)
    assert pl.t_s == pytest.approx(1.0)
    assert pl.phase == "roll"
    assert abs(pl.x) < 1e-12 and abs(pl.y - (R - A)) < 1e-12 and abs(pl.dphi) < 1e-12
    assert pl.normal_force_N == pytest.approx(M * G, rel=1e-9)
    assert abs(pl.tangential_force_N) < 1e-9


@pytest.mark.parametrize("T_Nm, phi0, dur_s, tol_rad", [(0.0, 0.6, 2.0, 1e-3),
                                                        (0.1, 0.0, 0.5, 1e-5)])
def test_rolling_without_slip_matches_eq15(T_Nm, phi0, dur_s, tol_rad):
    pl, r = run_rolling(T_Nm, phi0, dur_s, 2e-4)
    ref = eq15_phi(T_Nm, phi0, r["t"])
    assert np.max(np.abs(r["phi"] - ref)) < tol_rad
    assert np.ptp(r["phi"]) > 0.1          # it really moved
    assert r["phase"] == {"roll"}
    assert np.max(np.abs(r["gap"])) < 1e-9  # stays on the ground, no drift
    assert np.ptp(r["roll_inv"]) < 5e-5     # x - a sin(phi) + R phi: no slip (O(dt))


def test_rolling_converges_second_order_in_dt():
    """Issue 26: the velocities meet the constraint at the end-of-step geometry (the
    midpoint alone was first order, 5e-4 rad in 2 s at 2e-4 s)."""
    errs = []
    for dt in (4e-4, 2e-4, 1e-4):
        _, r = run_rolling(0.0, 0.6, 1.0, dt)
        errs.append(np.max(np.abs(r["phi"] - eq15_phi(0.0, 0.6, r["t"]))))
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    assert all(3.5 < q < 4.5 for q in ratios), (errs, ratios)
    assert errs[1] < 1e-6


def test_rolling_energy_constant_with_small_dt():
    pl, r = run_rolling(0.0, 0.6, 2.0, 2e-5)
    e_motion = M * G * A * (1 - math.cos(0.6))  # energy above the rest state
    drift = np.max(np.abs(r["E"] - (M * G * (R - A) + e_motion)))
    assert drift < 2e-4 * e_motion
    _, r2 = run_rolling(0.0, 0.6, 2.0, 2e-4)  # and the error shrinks with dt
    assert np.max(np.abs(r2["E"] - r2["E"][0])) > 5 * np.max(np.abs(r["E"] - r["E"][0]))


def test_touchdown_matches_eq5_projection():
    phi, u = 0.3, np.array([0.3, -1.0, 1.5])
    dt = 1e-7
    pl = Plant(dt_s=dt, state={"phi": phi, "dx": u[0], "dy": u[1], "dphi": u[2], "dphi_R": 7.0})
    pl.advance(dt, 0.0)
    sx, sy = -A * math.sin(phi), A * math.cos(phi) - R
    J = np.array([[1.0, 0.0, -sy], [0.0, 1.0, sx]])
    Minv = np.diag([1 / M, 1 / M, 1 / IS])
    proj = np.eye(3) - Minv @ J.T @ np.linalg.solve(J @ Minv @ J.T, J)
    u_expect = proj @ (u - np.array([0.0, G * dt, 0.0]))
    assert pl.phase == "roll"
    np.testing.assert_allclose([pl.dx, pl.dy, pl.dphi], u_expect, atol=1e-5)
    assert pl.dphi_R == 7.0                       # the free flywheel takes no impulse
    assert abs(pl.dy + sx * pl.dphi) < 1e-6       # no bounce: normal velocity 0
    assert pl.normal_force_N * dt > 0.5 * M       # a real impulse, about m |vN|


def test_vertical_drop_is_inelastic():
    pl = Plant(dt_s=2e-5, state={"y": R - A + 0.05})
    assert pl.phase == "flight"
    v_impact = math.sqrt(2 * G * 0.05)
    while pl.phase == "flight":
        pl.advance(2e-5, 0.0)
    assert pl.t_s == pytest.approx(v_impact / G, abs=1e-4)
    pl2 = Plant(dt_s=2e-5, state={"y": R - A + 0.05})
    pl2.advance(round(v_impact / G, 3) + 0.001, 0.0)   # one call across the touchdown
    assert pl2.phase == "roll" and pl2.phases_in_last_advance == {"flight", "roll"}
    pl.advance(0.1, 0.0)
    assert pl.phase == "roll" and abs(pl.dy) < 1e-9 and abs(pl.y - (R - A)) < 1e-12
    assert pl.energy_J() == pytest.approx(M * G * (R - A), abs=1e-9)  # all KE lost (eps=0)


def test_flywheel_spin_up_in_flight_work_equals_kinetic_energy():
    tau, dur = 0.2, 0.3
    pl = Plant(state={"y": 2.0, "dx": 0.4, "dy": 1.0, "dphi": 0.5})
    e0, th0, L0 = pl.energy_J(), pl.rel_angle_rad, pl.angular_momentum_Nms()
    pl.advance(dur, tau)
    work = tau * (pl.rel_angle_rad - th0)
    assert pl.phase == "flight"
    assert pl.energy_J() - e0 == pytest.approx(work, rel=1e-9)
    assert pl.motor_work_J == pytest.approx(work, rel=1e-12)
    assert pl.angular_momentum_Nms() == pytest.approx(L0, abs=1e-12)  # torque is internal
    w_rel0 = -0.5   # dphi_R - dphi at the start
    assert pl.rel_speed_rad_s == pytest.approx(w_rel0 + tau * dur * (1 / IR + 1 / IS), rel=1e-9)
    assert pl.y == pytest.approx(2.0 + 1.0 * dur - 0.5 * G * dur ** 2, abs=1e-12)  # ballistic
    assert pl.x == pytest.approx(0.4 * dur, abs=1e-12)


def test_large_torque_with_low_friction_slides():
    pl = Plant(params=RobotParams(mu=0.1))
    pl.advance(0.05, 0.5)
    assert pl.phase == "slide"
    assert abs(pl.tangential_force_N) == pytest.approx(0.1 * pl.normal_force_N, rel=1e-9)
    slip = pl.dx - (A * math.cos(pl.phi) - R) * pl.dphi
    assert abs(slip) > 1e-3
    assert np.sign(pl.tangential_force_N) == -np.sign(slip)   # friction opposes the slip
    sticky = Plant()
    sticky.advance(0.05, 0.5)
    assert sticky.phase == "roll"
    assert abs(sticky.tangential_force_N) <= sticky.normal_force_N


def test_advance_carries_fractional_substeps_and_rejects_bad_input():
    pl = Plant(dt_s=2e-4)
    for _ in range(10):
        pl.advance(0.00033, 0.0)
    assert pl.t_s == pytest.approx(0.0032, abs=1e-12)    # 16 substeps of the 16.5 asked
    for bad in (float("nan"), -1.0, "1", 1e6):
        with pytest.raises(PlantInputError):
            pl.advance(bad, 0.0)
    with pytest.raises(PlantInputError):
        pl.advance(0.001, float("inf"))
    with pytest.raises(PlantInputError):
        Plant(state={"y": 0.05})          # below the ground
    with pytest.raises(PlantInputError):
        Plant(state={"z": 1.0})
    with pytest.raises(PlantInputError):
        Plant(dt_s=0.0)
    with pytest.raises(PlantInputError):
        Plant(shape="disc")
