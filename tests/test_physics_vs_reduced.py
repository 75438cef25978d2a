"""The full model against the paper's reduced model (issue 12).

The reference is the paper's own model (eqs. 5, 8-9, 11-15: analysis.reduced), which
shares no code with the full model's kernel but the metric definition. What must hold:
  - started exactly on a reduced fixed point, the full model stays on it (mu = 100, where
    the no-slip touchdown of eq. 5 is feasible): <= 1e-5 rad per hop;
  - per hop the take-off state is the reduced map's to 1e-6 (issue 26: second order);
  - over the fixed-point controls of the 30 x 30 grid (touchdown resume, 20 s from rest)
    the terminal speeds agree: at mu = 100 (no slip) 95 % of them within 0.01 m/s (issue 26);
    at mu = 1, where half of them slip at touchdown, median |du| <= 0.04 m/s.
"""
import numpy as np
import pytest

from analysis.fixed_points import MAXIT, TOL, newton
from analysis.reduced.params import TABLE_I
from analysis.reduced.return_map import NDIAG, OK, STANCE_DT_S
from analysis.reduced.shapes import OffsetDisc
from analysis.reduced.simulate import simulate_reduced_batch
from analysis.sweep.controls import fixed_point_controls
from sim_plant.physics import Disc, RobotParams, simulate_batch
from sim_plant.physics.hops import pretakeoff_state, run_hops

PHI0, DPHI0 = -0.2, -2.0


@pytest.fixture(scope="module")
def fixed_point():
    jac, diag = np.zeros((2, 4)), np.zeros(NDIAG)
    st, T, dz, res, _ = newton(OffsetDisc().vector, TABLE_I.as_array(), PHI0, DPHI0, 0.2, 0.05,
                               STANCE_DT_S, TOL, MAXIT, jac, diag)
    assert st == OK and res < 1e-9
    return T, dz


def _hops(T, dz, n, mu, dt):
    prm, shp = RobotParams(mu=mu), Disc(0.2, 0.1)
    rows, _ = run_hops(T, dz, n, pretakeoff_state(prm, shp, PHI0, DPHI0, dz), prm, shp, dt_s=dt)
    assert len(rows) == n + 1
    return rows


def test_full_model_stays_on_a_reduced_fixed_point(fixed_point):
    T, dz = fixed_point
    rows = _hops(T, dz, 10, 100.0, 2e-4)
    dphi_per_hop = np.abs(np.diff(rows[:, 1]))
    assert dphi_per_hop.max() <= 1e-5, dphi_per_hop  # 4.4e-7 (issue 26; 1.3e-3 before)
    assert np.abs(rows[:, 2] - DPHI0).max() < 0.02  # the rate stays too
    # the gait period is the reduced one (t_flight + t_stance of the fixed point)
    from analysis.reduced.return_map import return_map
    r = return_map(PHI0, DPHI0, T, dz)
    assert np.diff(rows[:, 0]).mean() == pytest.approx(r["flight_s"] + r["stance_s"], abs=2e-3)


def test_per_hop_take_off_state_matches_the_reduced_map(fixed_point):
    """Issue 26: with the brake located where the charge reaches the limit and the second
    order step, one hop lands on the reduced map's (PHI0, DPHI0) to 1e-6 at dt 2e-4 s
    (before: 2.3e-4 rad and 2.8e-3 rad/s, the one step of brake charge, first order)."""
    T, dz = fixed_point
    errs = []
    for dt in (2e-4, 1e-4, 5e-5):
        rows = _hops(T, dz, 1, 100.0, dt)
        errs.append((dt, abs(rows[1, 1] - PHI0), abs(rows[1, 2] - DPHI0)))
    for dt, e_phi, e_dphi in errs:
        # reference: the reduced map returns exactly (PHI0, DPHI0)
        assert e_phi <= 1e-6 and e_dphi <= 1e-6, (dt, e_phi, e_dphi)
    # and the error shrinks with dt (not a dt-independent bias)
    assert max(errs[2][1:]) < max(errs[0][1:])


@pytest.fixture(scope="module")
def fixed_point_controls_30():
    return fixed_point_controls(30)


@pytest.fixture(scope="module")
def reduced_speeds(fixed_point_controls_30):
    c = fixed_point_controls_30
    r = simulate_reduced_batch(c["T_Nm"], c["dzeta_lim_Nms"], 20.0, "touchdown", 0.1, 2e-4)
    return np.asarray(r["mean_speed_m_per_s"])


# mu = 1: 51 % of the fixed points need more friction than 1 at touchdown (analysis.friction),
# so the median sits where the slipping half begins: 0.0326 m/s before issue 26, 0.0376 after
# (the full model's touchdown now acts at the touchdown geometry in one impulse: its slipping
# controls moved by 0.0055 m/s median, the non-slipping ones by 0.0008). mu = 100 (no slip):
# issue 26's target, at least 95 % of the controls within 0.01 m/s (was 301 of 566).
@pytest.mark.parametrize("mu, bound, median_max, share_min", [(1.0, 0.035, 0.04, 0.45), (100.0, 0.01, 1e-3, 0.95)])
def test_full_and_reduced_agree_over_the_fixed_point_controls(fixed_point_controls_30, reduced_speeds,
                                                              mu, bound, median_max, share_min):
    c = fixed_point_controls_30
    assert c["T_Nm"].size == 566  # the 30 x 30 grid's fixed points
    f = simulate_batch(c["T_Nm"], c["dzeta_lim_Nms"], duration_s=20.0, dt_s=2e-4, resume="touchdown",
                       params=RobotParams(mu=mu))
    d = np.abs(f["mean_speed_m_per_s"] - reduced_speeds)
    assert np.all(np.isfinite(d))
    assert np.median(d) <= median_max, np.median(d)
    assert np.mean(d <= bound) >= share_min, np.mean(d <= bound)
