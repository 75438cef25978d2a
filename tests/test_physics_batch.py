"""simulate_batch: same step function as Plant, the ideal controller, metrics."""

import numpy as np
import pytest

from sim_plant.physics import Disc, Ellipse, Plant, RobotParams, rest_state, simulate_batch
from sim_plant.physics import kernel as K
from sim_plant.physics.batch import RESUME_MODES, _paused_step
from sim_plant.physics.metrics import window_dict

P = RobotParams()
I_RED = P.reduced_inertia_kgm2


class Replay:
    """What the batch robot leaves: its state, and per engagement (t, x, ideal impulse, flew)."""

    def __init__(self, s, eng):
        self.s = s
        self.x = s[K.S_X]
        self.t_s = s[K.S_T]
        self.engagements = eng
        self.flew_since_engagement = s[K.S_FLEW] != 0.0


def plant_replay(T, dz, duration_s, dt_s, pause_s, resume="pause", shape=None):
    """The batch controller written out in Python on the kernel functions the Plant
    steps with: the brake charged to the limit within a step (kernel.charge_step), released
    the step after the lock, the torque resuming by rules.torque_resumes at its time in
    the step (batch._paused_step). Returns the replay and x at half time."""
    shape = shape or Disc(P.R_m, P.a_m)
    p = K.pack_params(P, shape, dt_s)
    s = rest_state(shape)
    scratch = np.empty(K.N_STATE)
    n = int(round(duration_s / dt_s))
    charging, flew, t_brake, eng = True, False, -np.inf, []
    x_half = 0.0
    for k in range(n):
        if k == n // 2:
            x_half = s[K.S_X]
        if charging:
            e = K.charge_step(s, p, shape.table, T, I_RED, dz, scratch)
        else:
            if s[K.S_LOCKED]:
                s[K.S_BLOCK] = s[K.S_LOCKED] = 0.0
            flew = flew or s[K.S_PHASE] == K.PHASE_FLIGHT
            e, resumed, stepped = _paused_step(s, p, shape.table, T, t_brake, pause_s, RESUME_MODES[resume], flew)
            if resumed:
                charging = True
                if not stepped:
                    e = K.charge_step(s, p, shape.table, T, I_RED, dz, scratch)
        if e:
            charging, flew, t_brake = False, False, s[K.S_ENG_T]
            eng.append((s[K.S_ENG_T], s[K.S_ENG_X], s[K.S_ENG_IDEAL], s[K.S_ENG_FLEW] != 0.0))
    return Replay(s, eng), x_half


def test_plant_steps_with_the_batch_kernel():
    """Plant.advance is kernel.step repeated: the step the batch's robots take between events."""
    pl = Plant(dt_s=2e-4)
    s = rest_state(Disc(P.R_m, P.a_m))
    p = K.pack_params(P, Disc(P.R_m, P.a_m), 2e-4)
    for tau in (0.3, 0.0, -0.2):
        pl.advance(0.05, tau)
        for _ in range(250):
            K.step(s, p, Disc(P.R_m, P.a_m).table, tau)
    assert pl.x == s[K.S_X] and pl.dphi == s[K.S_DPHI]


@pytest.mark.parametrize("resume", ["pause", "touchdown"])
def test_batch_matches_plant_step_for_step(resume):
    T, dz, dur, dt = 0.25, 0.05, 3.0, 2e-4
    r = simulate_batch(np.array([T]), np.array([dz]), duration_s=dur, dt_s=dt,
                       pause_s=0.1, resume=resume)
    pl, x_half = plant_replay(T, dz, dur, dt, 0.1, resume)
    assert r["x_final_m"][0] == pytest.approx(pl.x, abs=1e-12)
    late = [e for e in pl.engagements if e[0] >= dur / 2 - dt / 2]
    assert r["engagements"][0] == len(late) and len(late) >= 2
    assert r["impulse_sum_Nms"][0] == pytest.approx(sum(e[2] for e in late), rel=1e-12)
    # the window: whole gait cycles from the first to the last engagement of the 2nd half
    xs = [e[1] for e in late]
    assert r["distance_m"][0] == pytest.approx(xs[-1] - xs[0], abs=1e-12)
    assert r["mean_speed_m_per_s"][0] == pytest.approx(
        (xs[-1] - xs[0]) / (late[-1][0] - late[0][0]), rel=1e-9)
    assert r["impulse_per_distance_Ns"][0] == pytest.approx(
        sum(e[2] for e in late[:-1]) / abs(xs[-1] - xs[0]), rel=1e-9)
    assert r["gait_period_s"][0] == pytest.approx((late[-1][0] - late[0][0]) / (len(late) - 1), rel=1e-9)
    w = window_dict([e[0] for e in late], xs, [e[2] for e in late], dur / 2, x_half, pl.t_s, pl.x)
    for key in ("mean_speed_m_per_s", "impulse_per_distance_Ns", "gait_period_s", "window_cycles"):
        assert r[key][0] == pytest.approx(w[key], rel=1e-9), key
    # hops: engagements followed by a flight of >= 1 ms, whole run
    flags = [e[3] for e in pl.engagements[1:]] + [pl.flew_since_engagement]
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
    # the ideal brake fires where the charge reaches the limit, located within the step
    np.testing.assert_allclose(per, dz, rtol=1e-4)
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
