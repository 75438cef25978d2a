"""Real-time HIL: the controller process stopped mid-run (SIGTERM, SIGINT, SIGKILL).

SIGTERM / SIGINT: the controller makes the drive safe on its way out (torque zero,
disabled) within two control periods plus the link's latency. SIGKILL: nothing runs in
the controller, so the drive must end the torque by itself when the controller's
heartbeat stops (its heartbeat consumer, 50 ms here). Either way the recording
written so far stays readable.

Real time on a shared 2-core machine: a run in which the controller had already
faulted before the signal (a scheduling stall) proves nothing about the signal path,
so such a run is retried; after three, the test says so and skips.
"""

import csv
import json
import os
import signal

import pytest

from hil.realtime import run_realtime_hil
from hil.scenario import Scenario

TWO_PERIODS_MS = 2.0
LINK_LATENCY_MS = 3.0  # slcan on a pty, the plant loop's 1 ms step, process wake-up
HEARTBEAT_BOUND_MS = 50 + 2 * 10 + 5  # consumer timeout + two producer periods + the step


def _stopped_run(tmp_path, sig):
    for attempt in range(3):
        folder, report = run_realtime_hil(Scenario(duration_s=3.0, seed=attempt), out_root=str(tmp_path),
                                          plots=False, kill_controller_at_s=1.0, kill_signal=sig)
        if report["drive_enabled_at_kill"]:
            return folder, report
    pytest.skip("controller faulted before the signal in 3 real-time attempts: machine too loaded (%r)" % report)


def _ticks_readable(folder):
    with open(os.path.join(folder, "controller", "ticks.csv"), newline="") as f:
        rows = [r for r in csv.reader(f)]
    header, body = rows[0], rows[1:]
    complete = [r for r in body if len(r) == len(header)]
    assert len(complete) >= len(body) - 1  # at most the line being written when killed
    assert len(complete) > 500  # the hopping phase before the signal was recorded
    return complete


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_stop_signal_makes_the_drive_safe_within_two_periods(tmp_path, sig):
    folder, report = _stopped_run(tmp_path, sig)
    assert report["drive_safe_after_ms"] is not None
    assert report["drive_safe_after_ms"] <= TWO_PERIODS_MS + LINK_LATENCY_MS, report
    assert report["brake_commanded_released"]
    assert report["controller_exit"] == 130  # interrupted: the documented exit status (robbit/commands/exits.py)
    _ticks_readable(folder)
    with open(os.path.join(folder, "controller", "timing.json")) as f:
        assert json.load(f)["ticks"] > 500  # the recording was flushed and closed


def test_killed_controller_leaves_the_drive_to_its_heartbeat_consumer(tmp_path):
    folder, report = _stopped_run(tmp_path, signal.SIGKILL)
    assert report["controller_exit"] == -signal.SIGKILL
    assert report["drive_safe_after_ms"] is not None
    assert report["drive_safe_after_ms"] <= HEARTBEAT_BOUND_MS, report
    assert report["drive_error"] == "0x8130"  # EMCY heartbeat / life guard
    _ticks_readable(folder)
