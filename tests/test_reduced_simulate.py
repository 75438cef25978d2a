"""Time-domain simulation of the reduced model and its return map."""
import math

import numpy as np
import pytest

from analysis.baseline import scipy_return_map
from analysis.reduced.params import TABLE_I
from analysis.reduced.return_map import OK, return_map
from analysis.reduced.shapes import OffsetDisc, contact
from analysis.reduced.simulate import NSTAT, RESUME_PAUSE, run, simulate
from analysis.reduced.stance import kinetic_J, potential_J

P = TABLE_I.as_array()
SH = OffsetDisc().vector


def test_return_map_matches_independent_scipy_map():
    for z0, beta in (((-0.3, -3.0), (0.2, 0.05)), ((-0.5, -2.0), (0.25, 0.055)), ((-0.15, -4.0), (0.6, 0.05))):
        r = return_map(*z0, *beta)
        assert r["status"] == OK
        ref = scipy_return_map(*z0, *beta)
        assert np.allclose(r["z1"], ref, rtol=1e-7, atol=1e-8)


def test_return_map_sensitivities_match_finite_differences():
    p = np.array([-0.35, -2.5, 0.22, 0.05])
    r = return_map(*p)
    fd = np.zeros((2, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = 1e-6 * max(1.0, abs(p[j]))
        fd[:, j] = (return_map(*(p + e))["z1"] - return_map(*(p - e))["z1"]) / (2 * e[j])
    assert np.allclose(r["jac"], fd, rtol=1e-5, atol=1e-5)


def test_return_map_reports_no_takeoff():
    r = return_map(0.2, -3.0, 0.2, 0.05)
    assert r["status"] != OK and "take-off" in r["reason"]


def test_simulate_from_rest_hops_forward():
    r = simulate("reduced", 0.38, 0.052, duration_s=10.0)
    assert r["hops"] > 10
    assert r["mean_speed_m_per_s"] > 0.05
    assert 0.05 < r["gait_period_s"] < 1.0
    # each brake transfers the impulse limit, so impulse/distance = cycles * dz / distance
    # over the window of whole gait cycles (sim_plant.physics.metrics)
    assert r["window_cycles"] == r["brakes_second_half"] - 1
    expect = r["window_cycles"] * 0.052 / r["distance_m"]
    assert r["impulse_per_distance_Ns"] == pytest.approx(expect, rel=1e-6)
    assert r["gait_period_s"] == pytest.approx(
        (r["window_end_s"] - r["window_start_s"]) / r["window_cycles"], rel=1e-12)
    assert r["window_start_s"] >= 5.0


def test_simulate_trajectory_respects_contact():
    r = simulate("reduced", 0.3, 0.05, duration_s=3.0, trajectory=True, decimate=1)
    st = r["mode"] == 0
    fl = r["mode"] == 1
    assert st.any() and fl.any()
    sy = np.array([contact(SH, p)[1] for p in r["phi_rad"]])
    assert np.allclose(r["y_m"][st], -sy[st], atol=1e-12)      # rolling: CoM at the contact height
    assert np.all(r["y_m"][fl] + sy[fl] > -1e-9)               # flight: the disc stays above ground
    assert np.all(np.abs(r["brake_dzeta_Nms"] - 0.05) < 1e-6)  # brake at the impulse limit
    assert r["brake_took_off"].any()


def test_pause_timing_differs_from_touchdown_timing():
    a = simulate("reduced", 0.25, 0.05, duration_s=6.0, resume="touchdown", trajectory=True, decimate=1)
    b = simulate("reduced", 0.25, 0.05, duration_s=6.0, resume="pause", pause_s=0.1, trajectory=True, decimate=1)
    assert a["mean_speed_m_per_s"] != pytest.approx(b["mean_speed_m_per_s"], rel=1e-3)
    # with the pause, the torque is off for (at least) 0.1 s after each brake
    for tb in b["brake_t_s"][:-1]:
        k = np.searchsorted(b["t_s"], tb)
        window = (b["t_s"] > tb + 1e-9) & (b["t_s"] < tb + 0.1 - 1e-6)
        assert np.all(b["torque_on"][window] == 0), k


def test_stance_without_torque_conserves_energy():
    # start rolling at phi = 0 with the torque off for the whole run (long pause)
    s0 = np.array([0.0, -contact(SH, 0.0)[1], 0.0, 0.0, 0.0, -3.0, -3.0])
    s0[3] = contact(SH, 0.0)[1] * s0[5]
    traj = np.zeros((20000, 6))
    st = np.zeros(NSTAT)
    n = run(SH, P, 0.2, 10.0, 2.0, 2e-4, RESUME_PAUSE, 100.0, 1, traj, np.zeros((4, 5)), st, s0, 0)
    phi = traj[:n, 3]
    assert np.all(traj[:n, 4] == 0)
    # recover the rate from the trajectory and check J dphi^2/2 + V is constant
    t = traj[:n, 0]
    dphi = np.gradient(phi, t)
    E = np.array([kinetic_J(SH, P, p, w) + potential_J(SH, P, p) for p, w in zip(phi, dphi)])
    E0 = kinetic_J(SH, P, 0.0, -3.0)
    assert np.max(np.abs(E[5:-5] - E0)) < 1e-4 * E0
    assert phi.min() < -0.3 and phi.max() > 0.3  # it rolled both ways


def test_fast_roll_over_the_top_lifts_off():
    # CoM above the disc centre (phi = pi) and dphi^2 > g / a: the ground would have to pull
    s0 = np.array([0.0, -contact(SH, math.pi)[1], math.pi, 0.0, 0.0, -12.0, -12.0])
    traj = np.zeros((100, 6))
    st = np.zeros(NSTAT)
    n = run(SH, P, 0.2, 10.0, 0.01, 1e-4, RESUME_PAUSE, 100.0, 1, traj, np.zeros((4, 5)), st, s0, 0)
    assert traj[n - 1, 4] == 1


@pytest.mark.parametrize("kw, match", [
    (dict(flywheel_torque_Nm=-0.1), "torque"), (dict(impulse_limit_Nms=0.0), "impulse"),
    (dict(duration_s=-1.0), "duration"), (dict(resume="later"), "resume"), (dict(model="magic"), "model"),
    (dict(dt_s=float("nan")), "dt_s"),
])
def test_simulate_rejects_bad_input(kw, match):
    args = dict(model="reduced", flywheel_torque_Nm=0.2, impulse_limit_Nms=0.05, duration_s=1.0)
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        simulate(**args)


def test_general_shape_return_map_sensitivities():
    from analysis.reduced.shapes import Ellipse
    ell = Ellipse(0.2, 0.15, 0.0, -0.05)
    p = np.array([-0.3, -3.0, 0.25, 0.05])
    r = return_map(*p, shape=ell)
    assert r["status"] == OK
    fd = np.zeros((2, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = 1e-6 * max(1.0, abs(p[j]))
        fd[:, j] = (return_map(*(p + e), shape=ell)["z1"] - return_map(*(p - e), shape=ell)["z1"]) / (2 * e[j])
    assert np.allclose(r["jac"], fd, rtol=1e-5, atol=1e-5)
    # and it differs from the disc: the shape enters the dynamics
    assert not np.allclose(r["z1"], return_map(*p)["z1"], atol=1e-3)
