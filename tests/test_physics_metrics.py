"""The one metric definition (sim_plant/physics/metrics.py) and the friction demand of
eq. 5's touchdown (analysis/friction.py) against the full model's own contact solver."""
import math

import numpy as np
import pytest

from analysis import fixed_points
from analysis.friction import demand_summary, touchdown_friction_demand
from sim_plant.physics import Disc, Plant, RobotParams
from sim_plant.physics.hops import pretakeoff_state
from sim_plant.physics.metrics import window_dict


def test_window_is_whole_cycles_with_one_impulse_each():
    w = window_dict([10.0, 10.3, 10.6, 10.9], [1.0, 1.1, 1.25, 1.4], [0.05, 0.06, 0.07, 0.08],
                    10.0, 0.99, 20.0, 3.0)
    assert w["window_cycles"] == 3 and w["window_start_s"] == 10.0 and w["window_end_s"] == 10.9
    assert w["mean_speed_m_per_s"] == pytest.approx(0.4 / 0.9)
    assert w["impulse_per_distance_Ns"] == pytest.approx((0.05 + 0.06 + 0.07) / 0.4)  # not the last
    assert w["gait_period_s"] == pytest.approx(0.3)


def test_window_falls_back_to_the_plain_second_half():
    w = window_dict([12.0], [2.0], [0.05], 10.0, 1.0, 20.0, 3.0)
    assert w["window_cycles"] == 0 and math.isnan(w["gait_period_s"])
    assert w["mean_speed_m_per_s"] == pytest.approx(0.2)
    assert w["impulse_per_distance_Ns"] == pytest.approx(0.05 / 2.0)
    w = window_dict([], [], [], 10.0, 1.0, 20.0, 1.0)
    assert w["mean_speed_m_per_s"] == 0.0 and w["impulse_per_distance_Ns"] == math.inf
    with pytest.raises(ValueError, match="differ in length"):
        window_dict([1.0], [], [0.1], 0.0, 0.0, 1.0, 0.0)


@pytest.fixture(scope="module")
def grid():
    res = fixed_points.fixed_point_grid(30, 30)
    return res, touchdown_friction_demand(res)


def test_demand_summary_counts_the_infeasible_touchdowns(grid):
    res, d = grid
    s = demand_summary(d, res["T_Nm"])
    assert s["all"]["n"] == int(np.isfinite(res["T_Nm"]).sum()) == 566
    assert 0.4 < s["all"]["share_infeasible"] < 0.6            # about half (issue 12)
    assert s["flywheel_torque_gt_0.6Nm"]["share_infeasible"] == 1.0
    assert 0.4 < s["flywheel_torque_le_0.3Nm"]["median"] < 0.7


@pytest.mark.parametrize("target", [0.6, 2.0])
def test_demand_is_what_the_full_models_contact_solver_needs(grid, target):
    # the full model (its own exact LCP, mu = 100 so it sticks) lands from the fixed point's
    # take-off: the tangential over normal impulse of its touchdown steps is the demand
    res, d = grid
    i = int(np.nanargmin(np.abs(d - target)))
    phi, w, dz = (float(res[k].ravel()[i]) for k in ("phi_rad", "dphi0_rad_s", "dzeta_Nms"))
    prm, shp = RobotParams(mu=100.0), Disc(0.2, 0.1)
    dt = 1e-5
    pl = Plant(prm, shp, dt_s=dt, state=pretakeoff_state(prm, shp, phi, w, dz))
    pl.engage_now()
    pl.advance(dt, 0.0)
    pl.set_block(False)
    flew, LT, LN, n = False, 0.0, 0.0, 0
    for _ in range(200000):
        pl.advance(dt, 0.0)
        if pl.phase == "flight":
            flew = True
        elif flew:
            LT += pl.tangential_force_N
            LN += pl.normal_force_N
            n += 1
            if n == 3:
                break
    assert n == 3 and pl.phase == "roll"
    assert abs(LT / LN) == pytest.approx(d.ravel()[i], rel=0.01)
