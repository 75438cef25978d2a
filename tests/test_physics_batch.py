"""simulate_batch: same step function as Plant, the ideal controller, metrics."""

import numpy as np
import pytest

from sim_plant.physics import Ellipse, Plant, RobotParams, simulate_batch
from sim_plant.physics.metrics import window_dict

P = RobotParams()
I_RED = P.reduced_inertia_kgm2


def plant_replay(T, dz, duration_s, dt_s, pause_s, resume="pause", shape=None):
    """The batch controller written out in Python on top of Plant.advance(dt): the brake
    is released the step after the lock, the torque resumes after the pause or at the
    touchdown. Returns the plant, x at half time and x at each engagement."""
    pl = Plant(dt_s=dt_s, shape=shape)
    pl.x_at_engagement = []
    n = int(round(duration_s / dt_s))
    pause_steps = int(round(pause_s / dt_s))
    charging, count, flew = True, 0, False
    x_half = 0.0
    for k in range(n):
        if k == n // 2:
            x_half = pl.x
        tau = 0.0
        in_flight = pl.phase == "flight"
        if charging:
            if I_RED * pl.rel_speed_rad_s >= dz:
                pl.engage_now()
                pl.x_at_engagement.append(pl.x)
                charging, count, flew = False, 0, False
            else:
                tau = T
        else:
            count += 1
            if pl.brake_locked:
                pl.set_block(False)
            flew = flew or in_flight
            done = (not in_flight) if (resume == "touchdown" and flew) else count >= pause_steps
            if done:
                charging, tau = True, T
        pl.advance(dt_s, tau)
    return pl, x_half


@pytest.mark.parametrize("resume", ["pause", "touchdown"])
def test_batch_matches_plant_step_for_step(resume):
    T, dz, dur, dt = 0.25, 0.05, 3.0, 2e-4
    r = simulate_batch(np.array([T]), np.array([dz]), duration_s=dur, dt_s=dt,
                       pause_s=0.1, resume=resume)
    pl, x_half = plant_replay(T, dz, dur, dt, 0.1, resume)
    assert r["x_final_m"][0] == pytest.approx(pl.x, abs=1e-12)
    idx = [i for i, e in enumerate(pl.engagement_details) if e.t_s >= dur / 2 - dt / 2]
    late = [pl.engagement_details[i] for i in idx]
    assert r["engagements"][0] == len(late) and len(late) >= 2
    assert r["impulse_sum_Nms"][0] == pytest.approx(sum(e.ideal_impulse_Nms for e in late),
                                                    rel=1e-12)
    # the window: whole gait cycles from the first to the last engagement of the 2nd half
    xs = [pl.x_at_engagement[i] for i in idx]
    assert r["distance_m"][0] == pytest.approx(xs[-1] - xs[0], abs=1e-12)
    assert r["mean_speed_m_per_s"][0] == pytest.approx(
        (xs[-1] - xs[0]) / (late[-1].t_s - late[0].t_s), rel=1e-9)
    assert r["impulse_per_distance_Ns"][0] == pytest.approx(
        sum(e.ideal_impulse_Nms for e in late[:-1]) / abs(xs[-1] - xs[0]), rel=1e-9)
    assert r["gait_period_s"][0] == pytest.approx(
        (late[-1].t_s - late[0].t_s) / (len(late) - 1), rel=1e-9)
    w = window_dict([e.t_s for e in late], xs, [e.ideal_impulse_Nms for e in late],
                    dur / 2, x_half, pl.t_s, pl.x)
    for key in ("mean_speed_m_per_s", "impulse_per_distance_Ns", "gait_period_s", "window_cycles"):
        assert r[key][0] == pytest.approx(w[key], rel=1e-9), key
    # hops: engagements followed by a flight of >= 1 ms, whole run
    flags = [e.previous_flew for e in pl.engagement_details[1:]] + [pl.flew_since_engagement]
    assert r["hops"][0] == sum(flags) >= 2


def test_batch_metrics_are_consistent_and_deterministic():
    T = np.array([0.16, 0.2, 0.3, 0.16, 0.2, 0.3])
    dz = np.array([0.059, 0.05, 0.07, 0.059, 0.05, 0.07])
    r = simulate_batch(T, dz, duration_s=4.0)
    for k, v in r.items():
        assert v.shape == (6,), k
    assert np.all(r["finite"] == 1.0) and np.all(r["lcp_fallbacks"] == 0)
    np.testing.assert_array_equal(r["x_final_m"][:3], r["x_final_m"][3:])  # threads agree
    np.testing.assert_allclose(r["mean_speed_m_per_s"],
                               r["distance_m"] / (r["window_end_s"] - r["window_start_s"]))
    np.testing.assert_allclose(r["gait_period_s"],
                               (r["window_end_s"] - r["window_start_s"]) / r["window_cycles"])
    assert np.all(r["window_start_s"] >= 2.0) and np.all(r["window_end_s"] <= 4.0)
    assert np.all(r["window_cycles"] == r["engagements"] - 1)
    per = r["impulse_sum_Nms"] / r["engagements"]
    # the ideal brake fires on the first step past the limit: within one step of charge
    assert np.all(per >= dz) and np.all(per <= dz + I_RED * T * (1 / P.I_R_kgm2 + 1 / P.I_S_kgm2) * 2e-4 + 1e-12)
    assert np.all(r["hops"] >= 1) and np.all(np.abs(r["mean_speed_m_per_s"]) > 0.01)
    assert np.all(r["gait_period_s"] > 0.1)


def test_batch_other_shape_and_modes_run():
    e = Ellipse(0.15, 0.05)
    r = simulate_batch([0.38], [0.052], duration_s=2.0, shape=e, resume="touchdown")
    pl, _ = plant_replay(0.38, 0.052, 2.0, 2e-4, 0.1, "touchdown", shape=e)
    assert r["x_final_m"][0] == pytest.approx(pl.x, abs=1e-12)
    assert r["finite"][0] == 1.0


@pytest.mark.parametrize("kw", [dict(T_Nm=[0.1, 0.2], dzeta_lim_Nms=[0.05]),
                                dict(T_Nm=[0.1], dzeta_lim_Nms=[0.0]),
                                dict(T_Nm=[float("nan")], dzeta_lim_Nms=[0.05]),
                                dict(T_Nm=[0.1], dzeta_lim_Nms=[0.05], resume="later"),
                                dict(T_Nm=[0.1], dzeta_lim_Nms=[0.05], dt_s=0.0)])
def test_batch_rejects_bad_input(kw):
    with pytest.raises(ValueError):
        simulate_batch(**kw)
