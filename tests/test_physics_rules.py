"""Issue 26: one failed-brake impact and one torque-resume rule for both models."""
import numpy as np
import pytest

from analysis.reduced.params import TABLE_I
from analysis.reduced.shapes import OffsetDisc, contact
from analysis.reduced.simulate import FAILED_LOCKED, FAILED_SEQUENTIAL, simulate
from analysis.reduced.stance import brake_event
from sim_plant.physics import Disc, RobotParams, rest_state, simulate_batch
from sim_plant.physics import kernel as K
from sim_plant.physics import rules

P = TABLE_I.as_array()
SH = OffsetDisc().vector
K_NMS = P[1] * P[2] / (P[1] + P[2])
# issue 26: brake 2 of T = 0.181694 Nm, dzeta_lim = 0.048058 Nms (eq. 6 fails)
PHI, DPHI, DZ = 0.0605, -3.246, 0.048058


def rolling_state():
    """[x, y, phi, vx, vy, w, wR] rolling at (PHI, DPHI), flywheel charged to DZ."""
    sx, sy = contact(SH, PHI)[:2]
    return np.array([0.0, -sy, PHI, sy * DPHI, -sx * DPHI, DPHI, DPHI + DZ / K_NMS])


def momentum_about_contact(s):
    sx, sy = contact(SH, s[2])[:2]
    return P[1] * s[5] + P[2] * s[6] + P[0] * (sy * s[3] - sx * s[4])


def test_failed_brake_locks_pair_and_keeps_momentum_about_contact():
    s = rolling_state()
    L0 = momentum_about_contact(s)
    dzeta, took_off, at_once = brake_event(SH, P, 0, s, FAILED_LOCKED)
    assert not took_off and not at_once
    assert dzeta == pytest.approx(DZ, rel=1e-12)
    assert s[5] == s[6]  # the pair is locked
    assert momentum_about_contact(s) == pytest.approx(L0, rel=1e-12)
    sx, sy = contact(SH, PHI)[:2]
    assert s[4] + sx * s[5] == pytest.approx(0.0, abs=1e-12)  # contact point at rest
    assert s[3] - sy * s[5] == pytest.approx(0.0, abs=1e-12)
    assert 0.617 < s[5] < 0.620  # the issue's full-model value


def test_sequential_option_keeps_the_old_rule():
    s = rolling_state()
    brake_event(SH, P, 0, s, FAILED_SEQUENTIAL)
    assert s[6] - s[5] > 10.0  # flywheel left unlocked (issue: 13.2 rad/s relative)
    assert s[5] == pytest.approx(-0.444, abs=2e-3)


def test_full_kernel_failed_brake_is_the_locked_impact():
    prm = RobotParams(mu=100.0)
    shape = Disc(prm.R_m, prm.a_m)
    for dt in (1e-4, 2.5e-5):
        p = K.pack_params(prm, shape, dt)
        s = rest_state(shape)
        sx, sy = -prm.a_m * np.sin(PHI), prm.a_m * np.cos(PHI) - prm.R_m  # kernel.geom, disc
        s[K.S_PHI] = PHI
        s[K.S_Y] = -sy  # on the ground
        s[K.S_DX], s[K.S_DY] = sy * DPHI, -sx * DPHI
        s[K.S_DPHI], s[K.S_DPHIR] = DPHI, DPHI + DZ / K_NMS
        s[K.S_BLOCK] = s[K.S_FORCE] = 1.0
        assert K.step(s, p, shape.table, 0.0) == 1
        w = rules.locked_impact_rate(P[0], P[1], P[2], sx, sy, sy * DPHI, -sx * DPHI, DPHI, DPHI + DZ / K_NMS)
        assert s[K.S_DPHI] == s[K.S_DPHIR]
        assert s[K.S_DPHI] == pytest.approx(w, abs=0.01)
        assert s[K.S_PHASE] != K.PHASE_FLIGHT


def test_resume_rule():
    R = rules
    assert R.torque_resumes(R.RESUME_TOUCHDOWN, 0.05, 0.1, True, False)
    assert not R.torque_resumes(R.RESUME_TOUCHDOWN, 0.5, 0.1, True, True)
    assert not R.torque_resumes(R.RESUME_TOUCHDOWN, 0.05, 0.1, False, False)
    assert R.torque_resumes(R.RESUME_TOUCHDOWN, 0.1, 0.1, False, False)
    assert not R.torque_resumes(R.RESUME_PAUSE, 0.05, 0.1, True, False)
    assert R.torque_resumes(R.RESUME_PAUSE, 0.1, 0.1, True, True)


def test_reduced_resumes_pause_after_failed_brake():
    r = simulate("reduced", 0.181694, DZ, 3.0, resume="touchdown", pause_s=0.1, trajectory=True, decimate=1)
    failed = np.nonzero(~r["brake_took_off"])[0]
    assert failed.size > 0
    t, on = r["t_s"], r["torque_on"]
    tb = r["brake_t_s"][failed[0]]
    i = np.searchsorted(t, tb)
    j = i + int(np.argmax(on[i:] == 1))
    assert t[j] - tb == pytest.approx(0.1, abs=2e-4)  # not at once (the old rule)


@pytest.mark.parametrize("T, dz, u", [(0.181694, 0.048058, 0.0649), (0.1811, 0.06483, 0.3808)])
def test_both_models_agree_on_the_issue_examples(T, dz, u):
    red = simulate("reduced", T, dz, 20.0, resume="touchdown")["mean_speed_m_per_s"]
    full = simulate_batch([T], [dz], resume="touchdown", params=RobotParams(mu=100.0))["mean_speed_m_per_s"][0]
    assert red == pytest.approx(u, abs=5e-4)
    assert abs(full - red) < 0.005


def test_terminal_speed_converges_second_order_in_dt():
    """Issue 26 item 3: at T = 0.7656 Nm the two-step touchdown, the midpoint rolling
    constraint and the brake fired on the step after the limit made the full model
    first order (0.3325 / 0.3428 / 0.3470 m/s at dt 2e-4 / 1e-4 / 5e-5 s)."""
    T, dz = 0.76564277, 0.04978153  # a fixed-point control of the 30 x 30 grid
    u = {dt: simulate_batch([T], [dz], dt_s=dt, resume="touchdown", params=RobotParams(mu=100.0))
         ["mean_speed_m_per_s"][0] for dt in (2e-4, 1e-4, 2.5e-5)}
    e1, e2 = abs(u[2e-4] - u[2.5e-5]), abs(u[1e-4] - u[2.5e-5])
    assert e1 >= 3.0 * e2, u
    assert e1 < 0.005 * u[2.5e-5], u
    red = simulate("reduced", T, dz, 20.0, resume="touchdown")["mean_speed_m_per_s"]
    assert abs(u[2e-4] - red) < 1e-3
