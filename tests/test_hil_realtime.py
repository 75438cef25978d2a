"""Real-time HIL (hil/realtime.py): the controller in its own process (``robbit run``) on
python-can's slcan interface and a pty brake port, the plant paced by the wall clock.

One short run (2.5 s of hopping, ~5 s of wall time) shared by the module, tried a second
time only when the first ended in a deadline fault of the host (host_timing, in
tests/support/runs.py). Plus a lock-step reproduction of a start-up race seen in
real-time runs, and a slow brake boot.
"""

import csv
import json
import os

import can
import pytest

from hil.scenario import Scenario
from tests.support.runs import host_timing, retried_run

DURATION_S = 2.5


@pytest.fixture(scope="module")
def rt_run(tmp_path_factory):
    from hil.realtime import run_realtime_hil

    root = tmp_path_factory.mktemp("hil_rt")

    def run(attempt):
        folder = str(root / ("run%d" % attempt))
        _, summary = run_realtime_hil(Scenario(duration_s=DURATION_S, clock="realtime"), folder=folder,
                                      plots=False, progress=False)
        return folder, summary

    return retried_run(run)


def test_realtime_run_completes_with_its_files(rt_run):
    folder, summary, _ = rt_run
    for name in ("summary.json", "timing.json", "plant.csv", "hops.csv", "lab.toml", "controller.log",
                 os.path.join("controller", "ticks.csv"), os.path.join("controller", "can.log"),
                 os.path.join("controller", "brake_link.log")):
        assert os.path.isfile(os.path.join(folder, name)), name
    with open(os.path.join(folder, "summary.json"), encoding="utf-8") as f:
        assert json.load(f) == summary
    assert summary["clock"] == "realtime"
    # the controller ticked at 1 kHz for the whole run
    with open(os.path.join(folder, "controller", "ticks.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    assert 0.8 * DURATION_S * 1000 <= len(rows) <= DURATION_S * 1000 + 5
    assert float(rows[-1]["t_s"]) == pytest.approx(DURATION_S, abs=0.05)
    # the controller's CAN log (python-can's own Logger on the slcan bus) replays
    ids = {m.arbitration_id for m in can.LogReader(os.path.join(folder, "controller", "can.log"))}
    assert {0x080, 0x201, 0x181, 0x701} <= ids


def test_realtime_timing_has_period_errors_and_brake_delay(rt_run):
    _, _, timing = rt_run
    # both processes asked for SCHED_FIFO and locked memory, and say what they got
    for side in ("harness", "controller"):
        rt = timing["realtime"][side]
        assert rt["requested_priority"] == 40
        if os.geteuid() == 0:  # granted here; elsewhere the refusal is reported with the way to grant it
            assert (rt["policy"], rt["priority"], rt["memory_locked"]) == ("SCHED_FIFO", 40, True), rt
        else:
            assert rt["policy"] == "SCHED_FIFO" or "how_to_grant" in rt
    # what the controller's loop got: spin, CPU share against the kernel's RT throttling
    ctl = timing["realtime"]["controller"]
    with open("/proc/sys/kernel/sched_rt_runtime_us") as f:
        assert ctl["rt_throttle"]["sched_rt_runtime_us"] == int(f.read())
    loop = ctl["loop"]
    assert loop["learned"] and 0 < loop["spin_us"] <= loop["spin_cap_us"] <= 500
    assert 0 <= loop["spin_share"] <= loop["cpu_share"] < (ctl["rt_throttle"]["rt_share_limit"] or 1.0)
    assert loop["missed_deadlines"] >= 0 and loop["mean_tick_us"] > 0
    p50, p99 = timing["period_error_p50_us"], timing["period_error_p99_us"]
    assert isinstance(p50, float) and isinstance(p99, float)
    assert 0 <= p50 <= p99 < 1e6
    b = timing["brake_command_to_engagement_ms"]
    assert set(b) >= {"n", "median", "max"}
    if b["n"]:
        assert 0 < b["median"] <= b["max"] < 500


def test_realtime_run_hops(rt_run):
    _, summary, timing = rt_run
    assert summary["hops"] >= 1, "faults: %s" % (summary["faults"],)
    assert timing["brake_command_to_engagement_ms"]["n"] >= 1
    # servo travel (12 deg at 3.2 ms/deg) at least, the next pin at most 1/3 rev later
    assert 30 < timing["brake_command_to_engagement_ms"]["median"] < 200


def test_heartbeat_in_flight_during_nmt_start_is_not_a_fault(tmp_path):
    """Seen in real-time runs (controller can.log: NMT 01 01, then 701#7F 1.4 ms later,
    then statusword 0x0140 and fault DRIVE_NOT_OPERATIONAL at the first tick): the
    drive's heartbeat crossed our NMT START. Reproduced here in virtual time; once the
    drive has said operational, a pre-operational heartbeat is a fault again."""
    from firmware.epos2.client import BUSY, DONE
    from hil.lockstep import LockstepRig

    folder = str(tmp_path / "run")
    os.makedirs(folder)
    rig = LockstepRig(Scenario(duration_s=1.0), folder)
    try:
        drive, meas = rig.drive, rig.meas
        drive.start_up(rig.clock.now)
        for _ in range(5000):
            r = drive.start_up_step(rig.clock.now, meas)
            if r != BUSY:
                break
            rig.pump_devices()
            rig.time.advance(rig.period_us)
        assert r == DONE, drive.error_text()
        # the heartbeat the drive sent before it received our NMT START arrives now
        rig.emu_bus.send(can.Message(arbitration_id=0x701, data=[0x7F], is_extended_id=False))
        for _ in range(50):  # then the drive runs on, operational
            drive.read(rig.clock.now, meas)
            drive.write(rig.clock.now, 0)
            rig.pump_devices()
            rig.time.advance(rig.period_us)
        drive.read(rig.clock.now, meas)
        assert drive.fault == 0 and meas.drive_fault == 0, drive.error_text()
        assert meas.statusword & 0x417F == 0x0137  # still operation enabled
        rig.emu_bus.send(can.Message(arbitration_id=0x701, data=[0x7F], is_extended_id=False))
        drive.read(rig.clock.now, meas)
        assert "DRIVE_NOT_OPERATIONAL" in drive.error_text()
    finally:
        rig.close()


def test_slow_brake_boot_does_not_fault_the_drive_before_the_run(tmp_path):
    """An Arduino that takes 1.5 s to come up (reset on port open, slow boot) must not
    leave the drive unserviced after its TPDO watch is armed: before the fix in
    host/lab.py (brake READY first, then commissioning with the brake polled), the
    1.2 s without SYNC latched DRIVE_SILENT unseen and the first armed tick faulted."""
    from hil.realtime import run_realtime_hil

    folder = str(tmp_path / "run")
    try:
        _, summary = run_realtime_hil(Scenario(duration_s=0.3, clock="realtime", brake_boot_ms=1500),
                                      folder=folder, plots=False, progress=False)
    except RuntimeError as e:  # pre-flight refusing the run would be correct too
        assert "pre-flight failed" in str(e)
        return
    # latched before the run, it shows at the first tick (a later one is a host stall)
    silent = [f for f in summary["faults"] if "DRIVE_SILENT" in f["drive"] and f["t_s"] < 0.02]
    assert not silent, silent


def test_only_deadline_faults_and_the_drives_silence_count_as_the_hosts():
    silent = {"fault": "drive fault", "drive": "fault DRIVE_SILENT (0x10001)", "brake": "none"}
    assert host_timing([silent, {"fault": "control loop overrun", "drive": "ok"}])
    assert not host_timing([])  # a clean run is not retried
    assert not host_timing([{"fault": "drive fault", "drive": "fault EMCY 0x8130", "brake": "none"}])
    assert not host_timing([silent, {"fault": "brake link", "drive": "ok", "brake": "no ack"}])
