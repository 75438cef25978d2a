"""Real-time HIL: the controller process stopped mid-run (SIGTERM, SIGINT, SIGKILL).

SIGTERM / SIGINT: the controller makes the drive safe on its way out (torque zero,
disabled) within two control periods plus the link's latency. SIGKILL: nothing runs in
the controller, so the drive must end the torque by itself when the controller's
heartbeat stops (its heartbeat consumer, 50 ms here). Either way the recording
written so far stays readable.

A second and third signal during the shutdown only get noted (the safe path is
uninterruptible, the handlers are restored, events.jsonl has its stop line), and a
controller whose harness is SIGKILLed ends by itself (parent-death signal).

Real time on a shared 2-core machine: a run in which the controller had already
faulted before the signal (a scheduling stall) proves nothing about the signal path,
nor does a late safe drive that the harness saw only after its own poll stalled (the
host stopped the measuring process: ftrace showed its CPU without a single event for
5 ms). Such a run is tried again, up to three runs; the controller's own misses are
never retried (the runtime asks for SCHED_FIFO: a loaded host is no excuse).
``tests/load.py`` makes the load to try it.
"""

import csv
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from hil.realtime import run_realtime_hil
from hil.scenario import Scenario
from host.realtime import run_realtime

TWO_PERIODS_MS = 2.0
LINK_LATENCY_MS = 3.0  # slcan on a pty, the plant loop's 1 ms step, process wake-up
HEARTBEAT_BOUND_MS = 50 + 2 * 10 + 5  # consumer timeout + two producer periods + the step


ATTEMPTS = 3
PLANT_STEP_MS = 1.0  # the harness polls the drive's link every step


def _void(report, bound_ms):
    """Why this stopped run cannot judge the signal path, or None (see _stopped_run)."""
    if not report["drive_enabled_at_kill"]:
        return "faulted before the signal"
    safe_ms = report["drive_safe_after_ms"]
    stall_ms = max(0.0, report["harness_poll_gap_ms"] - PLANT_STEP_MS)
    if bound_ms is not None and safe_ms is not None and safe_ms > bound_ms >= safe_ms - stall_ms:
        return "drive safe after %.1f ms across a %.1f ms harness stall" % (safe_ms, report["harness_poll_gap_ms"])
    return None


def _stopped_run(tmp_path, sig, repeat_signal=0, bound_ms=None):
    """A real-time run stopped by ``sig``; returns (folder, kill report).

    Tried again (up to ATTEMPTS runs) only when the run cannot judge the signal path: the
    controller had faulted before the signal (a scheduling stall), or the safe drive was
    seen later than ``bound_ms`` only because the harness's own poll stalled (the miss
    is no larger than its longest gap beyond a step, ``harness_poll_gap_ms`` in the
    report). A miss larger than the stall is the controller's, for the caller to judge;
    every void attempt is named in the failure."""
    void = []
    for attempt in range(ATTEMPTS):
        folder, report = run_realtime_hil(Scenario(duration_s=3.0, seed=attempt), out_root=str(tmp_path),
                                          plots=False, kill_controller_at_s=1.0, kill_signal=sig,
                                          repeat_signal=repeat_signal)
        why = _void(report, bound_ms)
        if why is None:
            if report["drive_safe_after_ms"] is not None:  # measured inside the window from the kill
                assert 0 <= report["harness_poll_gap_ms"] <= report["drive_safe_after_ms"] + 0.1, report
            return folder, report
        void.append("%s %s" % (why, [e for e in _events(folder) if e["kind"] == "fault"]))
    pytest.fail("no real-time attempt of %d could judge the signal path: %s; the last report: %r"
                % (ATTEMPTS, "; ".join(void), report))


def test_only_a_miss_the_harness_stall_explains_is_tried_again():
    # seen under load (ftrace: the harness's CPU had no event for 5.06 ms): void
    seen = {"drive_enabled_at_kill": True, "drive_safe_after_ms": 5.6, "harness_poll_gap_ms": 5.3}
    assert "harness stall" in _void(seen, 5.0)
    assert _void(dict(seen, harness_poll_gap_ms=1.1), 5.0) is None  # the controller's own miss
    assert _void(dict(seen, drive_safe_after_ms=12.0), 5.0) is None  # more than the stall explains
    assert _void(dict(seen, drive_safe_after_ms=3.0), 5.0) is None  # within the bound: judged
    assert _void(dict(seen, drive_enabled_at_kill=False), 5.0) == "faulted before the signal"


def _events(folder):
    path = os.path.join(folder, "controller", "events.jsonl")
    if not os.path.exists(path):
        return []
    with open(path, encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]


def _ticks_readable(folder):
    with open(os.path.join(folder, "controller", "ticks.csv"), newline="") as f:
        rows = [r for r in csv.reader(f)]
    header, body = rows[0], rows[1:]
    complete = [r for r in body if len(r) == len(header)]
    assert len(complete) >= len(body) - 1  # at most the line being written when killed
    assert len(complete) > 500  # the hopping phase before the signal was recorded
    return complete


@pytest.mark.parametrize("sig,repeat", [(signal.SIGTERM, 0), (signal.SIGINT, 0), (signal.SIGTERM, 3),
                                        (signal.SIGINT, 3)])
def test_stop_signal_makes_the_drive_safe_within_two_periods(tmp_path, sig, repeat):
    folder, report = _stopped_run(tmp_path, sig, repeat_signal=repeat, bound_ms=TWO_PERIODS_MS + LINK_LATENCY_MS)
    assert report["drive_safe_after_ms"] is not None
    assert report["drive_safe_after_ms"] <= TWO_PERIODS_MS + LINK_LATENCY_MS, report
    assert report["brake_commanded_released"]
    assert report["controller_exit"] == 130  # interrupted: the documented exit status (robbit/commands/exits.py)
    _ticks_readable(folder)
    with open(os.path.join(folder, "controller", "timing.json")) as f:
        timing = json.load(f)
    assert timing["ticks"] > 500  # the recording was flushed and closed
    assert timing["stop_reason"] == sig.name
    stops = [e for e in _events(folder) if e["kind"] == "stop"]
    assert len(stops) == 1 and stops[0]["reason"] == sig.name, _events(folder)
    assert stops[0]["signals"][0] == sig.name
    with open(os.path.join(folder, "controller.log"), encoding="utf-8") as f:
        assert "Traceback" not in f.read()


class _SeamLoop:
    """A control loop (this test's seam) whose tick sends the process a stop signal and
    whose safe path is hit by two more, the way an impatient operator presses Ctrl-C."""

    def __init__(self, first_at=5):
        self.ticks = 0
        self.first_at = first_at
        self.safe_started = 0
        self.safe_completed = 0

    def begin(self):
        pass

    def tick(self):
        self.ticks += 1
        if self.ticks == self.first_at:
            os.kill(os.getpid(), signal.SIGTERM)
        return None

    def safe(self):
        self.safe_started += 1
        os.kill(os.getpid(), signal.SIGINT)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.01)  # the signals are handled here, in the middle of the safe path
        self.safe_completed += 1


def test_signals_during_the_safe_path_do_not_interrupt_it_and_handlers_come_back():
    marker = []

    def previous(signum, frame):  # what the caller had installed
        marker.append(signum)

    old_term = signal.signal(signal.SIGTERM, previous)
    old_int = signal.signal(signal.SIGINT, previous)
    try:
        loop = _SeamLoop()
        stats = run_realtime(loop, 1000, duration_s=1.0)  # before the fix: StopRequested out of safe()
        assert stats.stop_reason == "SIGTERM"
        assert loop.ticks == 5 and loop.safe_started == loop.safe_completed == 1
        assert signal.getsignal(signal.SIGTERM) is previous and signal.getsignal(signal.SIGINT) is previous
        assert marker == []  # the late signals went to the run's guard, not to the caller
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)


HARNESS = """
import sys
from hil.realtime import run_realtime_hil
from hil.scenario import Scenario
run_realtime_hil(Scenario(duration_s=20.0), folder=sys.argv[1], plots=False, progress=False)
"""


def _children(pid):
    out = []
    for tid in os.listdir("/proc/%d/task" % pid):
        with open("/proc/%d/task/%s/children" % (pid, tid)) as f:
            out += [int(x) for x in f.read().split()]
    return out


def _alive(pid):
    try:
        with open("/proc/%d/stat" % pid) as f:
            return f.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except FileNotFoundError:
        return False


def test_controller_ends_when_its_harness_is_killed(tmp_path):
    folder = str(tmp_path / "run")
    harness = subprocess.Popen([sys.executable, "-c", HARNESS, folder])
    try:
        events = os.path.join(folder, "controller", "events.jsonl")
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not any(e["kind"] == "start" for e in _events(folder)):
            assert harness.poll() is None, "the harness ended before the controller started"
            time.sleep(0.05)
        assert os.path.exists(events)
        controllers = _children(harness.pid)
        assert len(controllers) == 1
        time.sleep(0.5)
        harness.kill()
        harness.wait()
        ctl = controllers[0]
        gone_by = time.monotonic() + 5.0  # before the fix: the 20 s run went on
        while _alive(ctl) and time.monotonic() < gone_by:
            time.sleep(0.01)
        assert not _alive(ctl), "controller %d still running after its harness died" % ctl
    finally:
        if harness.poll() is None:
            harness.kill()
            harness.wait()
    stops = [e for e in _events(folder) if e["kind"] == "stop"]
    assert len(stops) == 1, _events(folder)
    # the parent-death signal, or the watch when the signal raced the start
    assert stops[0]["reason"] in ("SIGTERM",) or "harness" in stops[0]["reason"], stops


def test_killed_controller_leaves_the_drive_to_its_heartbeat_consumer(tmp_path):
    folder, report = _stopped_run(tmp_path, signal.SIGKILL, bound_ms=HEARTBEAT_BOUND_MS)
    assert report["controller_exit"] == -signal.SIGKILL
    assert report["drive_safe_after_ms"] is not None
    assert report["drive_safe_after_ms"] <= HEARTBEAT_BOUND_MS, report
    assert report["drive_error"] == "0x8130"  # EMCY heartbeat / life guard
    _ticks_readable(folder)


class _CountingLoop(_SeamLoop):
    def tick(self):
        self.ticks += 1


def test_a_watch_that_finds_a_reason_ends_the_run_safe():
    loop = _CountingLoop()
    stats = run_realtime(loop, 1000, duration_s=5.0, watch=lambda: "link gone" if loop.ticks >= 120 else None,
                         watch_every=50)
    assert stats.stop_reason == "link gone" and loop.ticks == 150  # checked every 50 ticks
    assert loop.safe_completed == 1


def test_the_lab_session_ends_a_run_whose_can_link_is_gone(tmp_path):
    import types

    import can

    from host.lab import LINK_GONE_ERRORS, LabSession
    from host.lab_config import LabConfig
    from host.ports.can_port import CanBusPort

    class _GoneBus:  # python-can raising what an unplugged adapter raises (the test's seam)
        def recv(self, timeout=None):
            raise can.CanOperationError("Could not read from serial device") from OSError(5, "EIO")

        def send(self, msg, timeout=None):
            raise can.CanOperationError("Could not write to serial device") from OSError(5, "EIO")

    session = LabSession(LabConfig({}), str(tmp_path))
    port = CanBusPort(_GoneBus())
    session.drive = types.SimpleNamespace(port=port)
    msg = [0, 0, bytearray(8)]
    for _ in range(LINK_GONE_ERRORS - 1):
        port.recv_into(msg)
    assert session._watch(None) is None
    port.send(0x080, bytearray(0), 0)
    assert session._watch(None).startswith("CAN link gone")
    assert "harness" in session._watch(os.getppid() + 12345)  # not our parent: gone
