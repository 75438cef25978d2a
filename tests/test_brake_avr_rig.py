"""``robbit rig --brake-board avr``: the rehearsal rig with the brake sketch's image as a
lab flashes it, run by simavr paced to the wall clock behind the brake pty, and the
unchanged ``robbit run`` against it; the brake faults that make sense in real time
injected into it. Skips like tests/test_brake_avr.py without the toolchain (fails
under CI); runs the loaded host spoiled before the fault was injected are tried once
more.
"""

import os
import subprocess
import sys
import time

import pytest

from hil.scenario import Scenario
from tests.support.need import need_avr
from tests.support.runs import ATTEMPTS, host_timing, read_json, run_against_rig, start_rig

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _host_spoiled(rc, log, summary, faulted):
    """True when a rig run says nothing of the brake board: the fault under test was
    never injected (the run ended or faulted before), or a run without one ended in a
    host-timing fault (a drive sample or heartbeat late on this loaded machine)."""
    if faulted:
        return "inject: " not in log
    faults = (summary or {}).get("faults") or []
    return rc != 0 and host_timing(faults)


def _rig_run(tmp_path, *rig_args):
    """``robbit rig --brake-board avr ...`` and ``robbit run --yes`` against it with the
    host-timing checks relaxed (a loaded machine must not fault first), tried once more
    when the host spoiled the run; returns (run exit status, its output, the rig's log,
    the run's summary, the rig's exit status)."""
    for attempt in range(ATTEMPTS):
        where = tmp_path / ("try%d" % attempt)
        where.mkdir()
        got = _rig_run_once(where, *rig_args)
        if not _host_spoiled(got[0], got[2], got[3], "--fault" in rig_args):
            break
    return got


def _rig_run_once(tmp_path, *rig_args):
    proc, cfg = start_rig(tmp_path, "--brake-board", "avr", "--duration-s", "2", *rig_args)
    r, _, log = run_against_rig(proc, cfg, tmp_path,
                                control={"stale_after_us": 200000, "current_fault_ticks": 200},
                                drive={"heartbeat_timeout_us": 500000, "tpdo_timeout_us": 500000,
                                       "master_heartbeat_timeout_ms": 500},
                                run={"overrun_ms": 500.0})
    summary = None
    if "recording: " in r.stdout:
        summary = read_json(os.path.join(r.stdout.split("recording: ")[1].split()[0], "summary.json"))
    return r.returncode, r.stdout + r.stderr, log, summary, proc.returncode


def test_rig_with_the_avr_board_rehearses_a_run(tmp_path):
    need_avr()
    rc, out, log, summary, rig_rc = _rig_run(tmp_path)
    assert rc == 0, out
    assert "(the AVR image under simavr)" in log and rig_rc == 0
    assert summary["hops"] >= 2 and summary["faults"] == []
    assert "kept up: yes" in log and "simulated MHz" in log


@pytest.mark.parametrize("fault", ["brake_no_ack", "serial_vanish"])
def test_brake_faults_injected_into_the_avr_rig_end_the_run_safe(tmp_path, fault):
    need_avr()
    import can

    rc, out, log, summary, _ = _rig_run(tmp_path, "--fault", fault, "--fault-at-s", "0.4")
    assert rc == 6, out
    assert "inject: %s" % fault in log
    assert summary["faults"][0]["fault"] == "brake link", summary["faults"]
    folder = out.split("recording: ")[1].split()[0]
    last = [m for m in can.LogReader(os.path.join(folder, "can.log")) if m.arbitration_id == 0x201][-1]
    assert bytes(last.data) == b"\x00\x00\x00\x00"


def test_garbage_from_the_avr_board_is_tolerated(tmp_path):
    need_avr()
    rc, out, log, summary, _ = _rig_run(tmp_path, "--fault", "serial_garbage", "--fault-at-s", "0.4")
    assert "inject: serial_garbage" in log and "clear: serial_garbage" in log
    assert rc == 0 and summary["faults"] == [], out


def test_servo_stall_in_the_avr_rig_keeps_the_block_out_while_the_image_reports_in_place():
    """The fault is injectable in real time: the horn stops, the plant never gets the
    block, and the image -- a hobby servo has no feedback -- still reports IN_PLACE. Its
    detection is the controller's (it must see the flywheel keep turning)."""
    need_avr()
    from firmware.brake.client import BrakeConfig
    from firmware.clock import MonotonicClock
    from hil.rig import EmulatedRobot
    from host.ports.serial_port import connect_brake

    rig = EmulatedRobot(Scenario(brake_board="avr"), faults=["servo_stall"], fault_at_s=0.0)
    try:
        port, client = connect_brake(rig.brake.path, BrakeConfig(ack_timeout_us=500000, engage_deadline_us=2000000,
                                                                 release_deadline_us=2000000,
                                                                 heartbeat_timeout_us=2000000))
        try:
            assert client.ready
            rig.torque_at_s = 0.0  # the controller "started": the stall is injected at once
            kinds = [k for k, _ in rig.step(0.0)]
            assert "inject" in kinds
            clock = MonotonicClock()

            class M:
                brake_engaged = brake_fault = 0

            m = M()
            client.command(clock.ticks_us(), True)
            t0 = time.monotonic()
            seen_block = False
            while not client.in_place and time.monotonic() - t0 < 3.0:
                client.poll(clock.ticks_us(), m)
                seen_block |= rig.brake.block_inserted
                time.sleep(0.001)
            assert client.in_place and m.brake_engaged == 1  # what the firmware predicts
            time.sleep(0.1)
            assert not seen_block and not rig.brake.block_inserted  # the horn never moved
            with rig.brake.lock:  # stalled where it was: released
                assert rig.brake.emu.model.stalled
                assert rig.brake.emu.servo_angle_deg == rig.brake.emu.servo.released_deg
        finally:
            port.close()
    finally:
        rig.close()


def test_rig_without_the_runner_says_how_to_build_it(tmp_path):
    """Run as a person would, in its own process: one line, exit 1, nothing on stdout."""
    env = dict(os.environ, PYTHONPATH=ROOT)
    code = ("import sys, pathlib; from sim_plant.avr_board import board; board.RUNNER = pathlib.Path(%r); "
            "from robbit.cli import main; sys.exit(main(['rig', '--brake-board', 'avr']))" % str(tmp_path / "none"))
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 1 and r.stdout == ""
    assert r.stderr.startswith("robbit rig: --brake-board avr: ") and ("scripts/setup builds it" in r.stderr
                                                                        or "apt-get install" in r.stderr)
    assert len(r.stderr.strip().splitlines()) == 1
    assert "Traceback" not in r.stderr


def test_rig_refuses_an_unknown_brake_board():
    r = subprocess.run([sys.executable, "-m", "robbit", "rig", "--brake-board", "arduino"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--brake-board: invalid choice: 'arduino'" in r.stderr and r.stdout == ""
