"""The speed hold in lock-step (issue 17): each hop's impulse, measured in the plant,
within 1 % of dzeta_lim; no torque against an engaged block beyond one control period;
the summary's impulse errors are eq. 9 of the plant's own engagements."""

import statistics

import pytest

from hil.lockstep import LockstepRig
from hil.scenario import Scenario
from hil.summary import percentile
from sim_plant.physics import RobotParams
from tests.support.need import need_micropython


def _run(tmp_path, **kw):
    ctl = kw.pop("controller", {})
    sc = Scenario(duration_s=3.0, controller=ctl, **kw)
    rig = LockstepRig(sc, str(tmp_path), log_writer="inline")
    try:
        summary, _ = rig.run()
    finally:
        rig.close()
    return rig, summary


@pytest.mark.parametrize("servo_us_per_deg, seed", [(2217, 1), (4117, 2)])  # servo travel -30 %, +30 %
def test_hold_transfers_the_limit_within_one_percent(tmp_path, servo_us_per_deg, seed):
    rig, s = _run(tmp_path, seed=seed, servo_us_per_deg=servo_us_per_deg, controller={"speed_hold": 1})
    assert s["faults"] == []
    assert s["pin_probe"]["ran"] and s["pin_probe"]["pins_known"]
    assert s["hops"] >= 4
    limit = s["impulse_limit_Nms"]
    for imp in s["hop_impulses_Nms"]:
        assert abs(imp - limit) <= 0.01 * limit, (imp, limit)
    # the torque never stays on against a pin resting on the block beyond one 1 ms period
    assert s["driven_against_block_max_ms"] <= 1.0 + 1e-9


def test_summary_errors_are_eq9_of_the_plants_engagements(tmp_path):
    rig, s = _run(tmp_path, controller={"speed_hold": 1})
    p = RobotParams()
    i_eff = p.I_S_kgm2 * p.I_R_kgm2 / (p.I_S_kgm2 + p.I_R_kgm2)  # eqs. 8-9, Table I
    t0 = rig.t0_us * 1e-6
    engs = [e for e in rig.plant.engagement_details if e.t_s >= t0]  # the probe's is before t0
    assert len(engs) == s["hops"] and len(rig.plant.engagement_details) == s["hops"] + 1
    errs = [i_eff * e.rel_speed_before_rad_s - s["impulse_limit_Nms"] for e in engs]
    assert s["impulse_error_median_Nms"] == pytest.approx(statistics.median(errs), abs=2e-6)
    assert s["impulse_error_p95_abs_Nms"] == pytest.approx(percentile([abs(e) for e in errs], 95), abs=2e-6)


def test_todays_controller_drives_the_engaged_block(tmp_path):
    # without the hold, the charge resumes at the end of the flight pause while the block
    # may still be in the gap: the check above can fail, and does here
    _, s = _run(tmp_path)
    assert s["speed_hold"] == 0
    assert s["driven_against_block_max_ms"] > 1.0
    assert abs(s["impulse_error_median_Nms"]) > 0.01 * s["impulse_limit_Nms"]


def test_hold_is_identical_inside_micropython(tmp_path):
    # the board's whole firmware with the hold, on CPython and inside MicroPython (no
    # pin probe there: the board starts hopping at once, its first hop coasts onto its pin)
    import os

    from hil.board_run import run_board_lockstep

    need_micropython()
    folders = {}
    for rt in ("cpython", "micropython"):
        sc = Scenario(duration_s=1.5, runtime="board", controller={"speed_hold": 1})
        folders[rt], s = run_board_lockstep(sc, rt, folder=str(tmp_path / rt))
        assert s["hops"] >= 2 and s["faults"] == []
        limit = s["impulse_limit_Nms"]
        assert all(abs(i - limit) <= 0.01 * limit for i in s["hop_impulses_Nms"][1:])
    for name in ("ticks.csv", "can.log", "brake_link.log", "plant.csv", "hops.csv"):
        with open(os.path.join(folders["cpython"], name), "rb") as a, \
                open(os.path.join(folders["micropython"], name), "rb") as b:
            assert a.read() == b.read(), name


def test_faults_during_the_hold_reach_the_safe_state(tmp_path, monkeypatch):
    # the brake and encoder faults of the fault matrix, with the hold on: safe within
    # each fault's bound and resumed after the reset, as without it
    import functools

    import hil.fault_matrix as fm

    monkeypatch.setattr(fm, "Scenario", functools.partial(Scenario, controller={"speed_hold": 1}))
    rows = fm.run_matrix(str(tmp_path), names=("servo_stall", "brake_no_ack", "encoder_stuck"))
    for r in rows:
        assert r["verdict"] == "pass", r
        assert r["detection_ms"] is not None and r["safe_ms"] <= r["bound_ms"], r
        assert r["recovered"], r
