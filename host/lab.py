"""The lab session: the real EPOS2 over a python-can adapter and the real Arduino over
pyserial, with the controller running in real time on this PC.

``with LabSession(lab_config, folder) as session:`` opens the ports; ``preflight()``
before any torque (drive-side supervision configured; the drive's motor and sensor
setup against the lab file, every mismatch named; drive identity, NMT state, mode and
heartbeat by commissioning; the brake's READY and a test engage/release), then
``run()`` (explicitly armed by the caller). Every way out of ``run`` ends in the safe
state with the recording flushed; every way out of the ``with`` block makes the robot
safe and closes everything (``open()``/``close()`` do the same by hand).

Long module: opening, pre-flight and the armed run all work on the parts ``open()``
makes; the pre-flight (``preflight`` to ``_servo_latency``) is the part to split out next.
"""

from __future__ import annotations

import logging
import os
import time
from typing import Any, Callable, TextIO, TypeVar

import can

from firmware.brake.client import BrakeClient, BrakeConfig, wait_ready
from firmware.clock import MonotonicClock
from firmware.controller import HopController
from firmware.epos2.client import DONE, Epos2Client, Epos2Config, commission
from firmware.loop import ControlLoop
from firmware.measurement import Measurement
from firmware.ticks import ticks_diff
from host.controller_side import ControllerSide
from host.drive_setup import read_drive_setup, read_error_history, setup_detail, setup_mismatches
from host.drive_supervision import disarm_consumer, supervision_check
from host.keep_alive import KeepAlive
from host.lab_config import LabConfig
from host.lab_run import HARNESS_PID_ENV, LabRun, harness_pid, lab_summary, realtime_grant
from host.recording import RunRecorder, write_json_atomic
from host.ports.adapter_probe import check_serial_port, probe_adapter
from host.ports.can_open import StampedRecorder, open_bus
from host.ports.can_port import CanBusPort
from host.ports.serial_port import MicrosecondClock, RecordingBytePort, SerialBytePort
from host.realtime import StopRequested, StopSignals, run_realtime, safe_uninterruptibly
from host.sched import drop_realtime, end_with_parent, parent_gone, request_realtime

log = logging.getLogger(__name__)

# HARNESS_PID_ENV is re-exported: hil/realtime.py reads it from here
__all__ = ["HARNESS_PID_ENV", "LINK_GONE_ERRORS", "Check", "DeviceOpenError", "LabSession", "PreflightError"]

# consecutive CAN link failures (port gone, adapter unplugged, pty closed) that end a
# run: the drive's own heartbeat consumer has made it safe long before
LINK_GONE_ERRORS = 100

SETUP_CHECK = "drive motor and sensor setup"
COMMISSIONING_CHECK = ("drive commissioning (identity, NMT, current mode -3, output current limit, PDOs, "
                       "heartbeat, enabled state confirmed by TPDO1)")

Check = tuple[str, bool, str]  # (name, passed, detail): one row of the pre-flight report

_Part = TypeVar("_Part")


def _brake_fault(brake: BrakeClient) -> str:
    """A brake check's detail: the client's fault in words, or "" (nothing to add:
    the report leaves the detail out) when it has none."""
    return brake.fault_name() if brake.fault else ""


def _made(part: _Part | None, what: str) -> _Part:
    """``part`` of the session, which open() makes (None before): AssertionError naming it."""
    assert part is not None, "%s is made by LabSession.open()" % what
    return part


class PreflightError(RuntimeError):
    """A pre-flight check failed; ``report`` lists every check with its result."""

    def __init__(self, report: list[Check]) -> None:
        self.report = report
        failed = [r for r in report if not r[1]]
        super().__init__("; ".join("%s: %s" % (r[0], r[2]) for r in failed))


class DeviceOpenError(RuntimeError):
    """A port or adapter of the session could not be opened (``cause``: what the port
    raised; its text is this error's). What was opened before it is closed again."""

    def __init__(self, cause: BaseException) -> None:
        super().__init__(str(cause))
        self.cause = cause


class _DisabledLinks:
    """The links of ``session`` serviced with the drive disabled (LabSession.hold_disabled)."""

    def __init__(self, session: LabSession) -> None:
        self.session = session

    def service_links(self) -> None:
        s = self.session
        drive, brake = _made(s.drive, "the drive client"), _made(s.brake, "the brake client")
        now = s.clock.ticks_us()
        drive.read(now, s.meas)
        drive.safe(now)
        brake.poll(now, s.meas)

    def safe(self) -> None:
        self.session.safe()


class LabSession:
    """Ports, clients and loop of one lab run (see module docstring).

    ``allow_unsupervised``: arm even when the drive is not told to watch this PC
    (drive.master_heartbeat_ms = 0): a dead PC then leaves the drive at its last
    current. Only by explicit request; logged loudly (events.jsonl, stderr)."""

    def __init__(self, lab: LabConfig, folder: str, clock: MicrosecondClock | None = None,
                 allow_unsupervised: bool = False) -> None:
        self.allow_unsupervised = allow_unsupervised
        self.lab = lab
        self.folder = folder
        self.clock = clock or MonotonicClock()
        self.meas = Measurement()
        # the parts open() makes; close() closes those that were made
        self.bus: can.BusABC | None = None
        self.can_log: StampedRecorder | None = None
        self.drive: Epos2Client | None = None
        self.brake: BrakeClient | None = None
        self.brake_port: SerialBytePort | None = None
        self._brake_log: TextIO | None = None
        self.controller = HopController(lab.control)
        self.servo_travel_us: int | None = None  # measured by the pre-flight engage test
        self.loop: ControlLoop | None = None
        self.side: ControllerSide | None = None  # the clients and the loop, made by open()
        self.rec: RunRecorder | None = None
        self._locked: dict | None = None  # what open() was granted of real-time scheduling and locked memory
        self.adapter_version: str | None = None  # the CAN adapter's answer to open()'s probe
        self._consumer_armed = False  # commissioning may have armed the drive's watch of our heartbeat
        self.disarm_error: str | None = None  # why close() could not switch that watch off

    # --- open and close -----------------------------------------------------------
    def __enter__(self) -> LabSession:
        """``open()``; a port that fails raises DeviceOpenError, after what was opened
        before it is closed again (so does an interrupt, re-raised as it is)."""
        try:
            self.open()
        except BaseException as e:
            self.close()
            if isinstance(e, Exception):
                raise DeviceOpenError(e) from e
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def open(self) -> LabSession:
        """Ask the CAN adapter who it is (host.ports.adapter_probe: nothing else is
        touched when it does not answer), lock the memory, open the CAN bus (with
        can.log) and the brake port (with brake_link.log), the recorder and the control
        loop; raises what a port raises."""
        # lock the memory before any link has a deadline: mlockall faults in every page
        # of the process at once, which takes long enough (tens of ms in a big process)
        # to trip the drive's consumer of our heartbeat if it ran after commissioning.
        # Real-time scheduling from here on too: pre-flight and commissioning have
        # deadlines (SDO answers, the brake's heartbeat, the drive's watch of ours), and
        # a loaded host let them pass (issue 16: SDO timeouts, "brake heartbeat lost");
        # every wait there sleeps, so it takes little of the real-time budget
        # before anything else: a stale file may name other people's terminals
        self.adapter_version = probe_adapter(self.lab.can)
        check_serial_port(self.lab.brake["port"])  # nor may the brake port be a terminal
        self._locked = request_realtime(self.lab.run["rt_priority"], self.lab.run["lock_memory"])
        c = self.lab.can
        os.makedirs(self.folder, exist_ok=True)
        self.bus = open_bus(dict(c, options=self.lab.can_options))
        self.can_log = StampedRecorder(can.Logger(os.path.join(self.folder, "can.log")), c["channel"])
        b = self.lab.brake
        self._brake_log = open(os.path.join(self.folder, "brake_link.log"), "w", buffering=1, encoding="utf-8")
        self.brake_port = SerialBytePort(b["port"], baudrate=b["baudrate"])
        self.side = side = ControllerSide(self.clock, self.controller, CanBusPort(self.bus, recorder=self.can_log),
                              self._drive_config(),
                              RecordingBytePort(self.brake_port, clock=self.clock, max_records=0, stream=self._brake_log),
                              BrakeConfig(ready_timeout_us=int(b["ready_timeout_s"] * 1e6)),
                              overrun_us=int(self.lab.run["overrun_ms"] * 1000))
        self.meas, self.drive, self.brake, self.loop = side.meas, side.drive, side.brake, side.loop
        self.rec = RunRecorder(self.folder, with_plant=False)
        return self

    def _drive_config(self) -> Epos2Config:
        """The drive client's configuration from [can], [drive] and the control."""
        cfg = self.lab.control
        d = self.lab.drive
        return Epos2Config(
            node_id=self.lab.can["node_id"], gear=cfg.gear_ratio, kt_Nm_per_A=cfg.torque_constant_Nm_per_A,
            current_limit_mA=cfg.current_limit_mA, heartbeat_ms=d["heartbeat_ms"],
            heartbeat_timeout_us=d["heartbeat_timeout_us"], tpdo_timeout_us=d["tpdo_timeout_us"],
            output_current_mA=d["output_current_mA"], continuous_current_mA=d["continuous_current_mA"],
            master_heartbeat_ms=d["master_heartbeat_ms"],
            master_heartbeat_timeout_ms=d["master_heartbeat_timeout_ms"],
            abort_connection_option=d["abort_connection_option"], sdo_timeout_us=d["sdo_timeout_ms"] * 1000,
            required_output_current_mA=abs(cfg.current_mA))

    def close(self) -> None:
        """Make the robot safe, leave real-time scheduling and close every part that was
        opened: each one even if another fails (a failure is logged), the CAN bus last
        (its failure is raised); the drive's watch of this PC switched off in between,
        while our heartbeat still goes out. Idempotent."""
        self.safe()
        self.end_supervision()
        self.loop = None  # closed devices are not driven again
        drop_realtime()
        for what, close in (("the recording", None if self.rec is None else self.rec.close),
                            ("can.log", None if self.can_log is None else self.can_log.stop),
                            ("the brake port", None if self.brake_port is None else self.brake_port.close),
                            ("brake_link.log", None if self._brake_log is None else self._brake_log.close)):
            if close is not None:
                try:
                    close()
                except Exception as e:  # the others and the bus must still be closed
                    log.warning("closing %s failed: %s: %s", what, type(e).__name__, e)
        self.rec = self.can_log = self.brake_port = self._brake_log = None
        bus, self.bus = self.bus, None
        if bus is not None:
            bus.shutdown()

    def end_supervision(self) -> None:
        """After the safe state, before our heartbeat stops: the drive's consumer of it
        off (host.drive_supervision), so an orderly end leaves no heartbeat fault; only
        when commissioning may have armed it. Never raises: a failure is recorded,
        logged and kept in ``disarm_error`` (the drive then faults as for a dead PC)."""
        if not self._consumer_armed or self.bus is None or self.drive is None:
            return
        self._consumer_armed = False
        try:
            self.disarm_error = disarm_consumer(self.drive, self.clock, self.meas)
        except Exception as e:  # the ports must still be closed
            self.disarm_error = "%s: %s" % (type(e).__name__, e)
        if self.disarm_error is not None:
            log.warning("switching off the drive's watch of this PC failed: %s", self.disarm_error)
        if self.rec is not None:
            self.rec.event(0.0, "supervision_off", disarmed=self.disarm_error is None, error=self.disarm_error)

    def safe(self) -> None:
        """Torque zero, drive disabled, brake released; never raises (a failure is
        recorded as a safe_error event and logged)."""
        if self.loop is None:
            return
        try:
            self.loop.safe()
        except Exception as e:  # the safe path must not stop at the first broken device
            log.warning("making the robot safe failed: %s: %s", type(e).__name__, e)
            if self.rec is not None:
                self.rec.event(0.0, "safe_error", error="%s: %s" % (type(e).__name__, e))

    # --- pre-flight ---------------------------------------------------------------
    def preflight(self, test_brake: bool = True) -> list[Check]:
        """Bring the devices up and check them; returns the report (name, passed,
        detail) or raises PreflightError with it, the robot made safe.

        The brake comes first (an Uno resets when its port opens and needs a while);
        then the drive is commissioned while the brake link is kept polled, and from
        then on the drive link is serviced in every wait, so that the drive's heartbeat
        consumer never sees the controller fall silent."""
        rec, brake = _made(self.rec, "the recorder"), _made(self.brake, "the brake client")
        report = [supervision_check(self.lab.drive, self.allow_unsupervised, rec)]
        ready = wait_ready(brake, self.clock, self.meas, idle=self._sleep)
        report.append(("brake READY", ready, _brake_fault(brake)))
        report.append(self._setup_check())
        commissioned = self._commission(report)
        if ready and test_brake:
            report += self._brake_test(drive=commissioned)
        return self._settled(rec, report)

    def _setup_check(self) -> Check:
        """The drive's motor and sensor setup against [drive] (host.drive_setup)."""
        try:
            drive = _made(self.drive, "the drive client")
            values = read_drive_setup(drive, self.clock, self.meas, poll=self._poll_brake)
        except RuntimeError as e:
            return (SETUP_CHECK, False, str(e))
        bad = setup_mismatches(values, self.lab.drive, abs(self.lab.control.current_mA))
        return (SETUP_CHECK, not bad, setup_detail(values, bad))

    def _commission(self, report: list[Check]) -> bool:
        """Commission the drive when every check in ``report`` passed (nothing is
        enabled on a drive that fails them) and append its row and, once commissioned,
        whether its TPDO1 arrives. True when the drive is commissioned."""
        drive = _made(self.drive, "the drive client")
        r = None
        if all(x[1] for x in report):
            self._consumer_armed = self.lab.drive["master_heartbeat_ms"] > 0
            r = commission(drive, self.clock, self.meas, poll=self._poll_brake)
        report.append((COMMISSIONING_CHECK, r == DONE, drive.error_text() if r is not None else "not attempted"))
        if r != DONE:
            return False
        self.meas.reset()  # only a TPDO sent after commissioning counts
        ok = self._wait(lambda: self.meas.valid, 0.5, drive=True)
        report.append(("drive TPDO1 arriving", ok, "statusword 0x%04X" % self.meas.statusword))
        return True

    def _brake_test(self, drive: bool) -> list[Check]:
        """Engage, then release, each within 1 s (``drive``: service the commissioned
        drive meanwhile); the engagement's servo travel goes to the speed hold."""
        brake = _made(self.brake, "the brake client")
        rows = []
        for engage in (1, 0):
            brake.command(self.clock.ticks_us(), engage)
            ok = self._wait(lambda: brake.in_place and not brake.fault, 1.0, drive=drive)
            rows.append(("brake test %s" % ("engage" if engage else "release"), ok, _brake_fault(brake)))
            if engage and ok:
                rows.append(self._servo_latency())
        return rows

    def _servo_latency(self) -> Check:
        """The servo's travel, from the board's own times of the engage test (ACK: the
        pulse that starts the move; IN_PLACE: the block in the gap): the speed hold's
        first estimate of when the block may be in (it learns it again every hop)."""
        brake = _made(self.brake, "the brake client")
        travel_us = ticks_diff(brake.in_place_board_us, brake.ack_board_us)
        ok = 0 < travel_us < 1000000
        if ok:
            self.controller.set_servo_travel(travel_us)
        self.servo_travel_us = travel_us if ok else None
        return ("servo travel ACK to IN_PLACE %.1f ms (board clock)" % (travel_us * 1e-3), ok,
                "given to the speed hold" if self.controller.hold is not None else "speed hold off")

    # --- the links between runs ---------------------------------------------------
    def _sleep(self, _now=None) -> None:
        time.sleep(0.0005)

    def _poll_brake(self, now: int) -> None:
        """The brake link's service while the drive's SDO answers are awaited."""
        _made(self.brake, "the brake client").poll(now, self.meas)
        self._sleep()

    def _wait(self, cond: Callable[[], bool], timeout_s: float, drive: bool) -> bool:
        """Service the links (``drive``: both, else the brake's) until ``cond()`` or
        ``timeout_s`` passes; returns whether ``cond()`` came true."""
        start = self.clock.ticks_us()
        while ticks_diff(self.clock.ticks_us(), start) < timeout_s * 1e6:
            if drive:
                self.service_links()
            else:
                _made(self.brake, "the brake client").poll(self.clock.ticks_us(), self.meas)
            if cond():
                return True
            time.sleep(0.001)
        return False

    def keep_alive(self) -> KeepAlive:
        """A context manager servicing both links (zero current, SYNC, master heartbeat,
        brake pings) from a thread while the operator decides whether to arm."""
        return KeepAlive(self)

    def hold_disabled(self) -> KeepAlive:
        """A context manager servicing both links from a thread with the drive held
        disabled (the safe controlword, SYNC, the brake polled): between the runs of a
        series, while the operator carries the robot back (``next_run`` enables it)."""
        return KeepAlive(_DisabledLinks(self))

    def next_run(self, lab: LabConfig, folder: str) -> list[Check]:
        """Between the runs of a series (robbit campaign): the next run's recording in
        ``folder`` and a fresh controller for ``lab.control`` (the servo travel that
        pre-flight measured kept), then the drive, disabled since the last run's safe
        state, commissioned afresh (enabled, its watch of this PC on again). Returns the
        commissioning rows; PreflightError when they fail (the robot made safe)."""
        rec = _made(self.rec, "the recorder")
        loop, side = _made(self.loop, "the control loop"), _made(self.side, "the controller side")
        rec.close()
        self.lab, self.folder = lab, folder
        os.makedirs(folder, exist_ok=True)
        self.rec = new_rec = RunRecorder(folder, with_plant=False)
        self.controller = HopController(lab.control)
        if self.servo_travel_us is not None:
            self.controller.set_servo_travel(self.servo_travel_us)
        side.controller = loop.controller = self.controller
        report = [self._brake_link_again()]
        self._commission(report)
        return self._settled(new_rec, report, between_runs=True)

    def _settled(self, rec: RunRecorder, report: list[Check], **extra: Any) -> list[Check]:
        """``report`` recorded as the run's "preflight" event (``extra`` added to it) and
        returned when every row passed; else the robot made safe, the drive's watch of
        this PC ended, and PreflightError raised."""
        rec.event(0.0, "preflight", report=[list(x) for x in report], **extra)
        if not all(x[1] for x in report):
            self.safe()
            self.end_supervision()
            raise PreflightError(report)
        return report

    def _brake_link_again(self) -> Check:
        """A brake link fault of the last run forgotten (BrakeClient.clear_fault: the
        link resynchronised) and the link watched for 0.3 s: the row says whether it
        holds (a cause not fixed faults it again)."""
        brake = _made(self.brake, "the brake client")
        had = brake.fault_name() if brake.fault else ""
        if brake.fault:
            brake.clear_fault(self.clock.ticks_us())
        self._wait(lambda: False, 0.3 if had else 0.0, drive=False)
        ok = bool(brake.ready) and not brake.fault
        detail = _brake_fault(brake) or ("the last run's %s cleared, the link resynchronised" % had if had else "")
        return ("brake link", ok, detail)

    def error_history(self) -> tuple[int, list[int]]:
        """The drive's error history (host.drive_setup.read_error_history: the count, the
        newest codes first), read between runs with the brake link serviced meanwhile."""
        drive = _made(self.drive, "the drive client")
        return read_error_history(drive, self.clock, self.meas, poll=self._poll_brake)

    def link_problem(self) -> str | None:
        """What went wrong on a link since pre-flight (e.g. while waiting to arm), or None."""
        drive, brake = _made(self.drive, "the drive client"), _made(self.brake, "the brake client")
        if drive.fault:
            return "the drive link faulted (%s)" % drive.error_text()
        if brake.fault:
            return "the brake link faulted (%s)" % brake.fault_name()
        return None

    def service_links(self) -> None:
        """One service of both links outside the run: read the drive, command zero
        current (with SYNC and the master heartbeat), poll the brake."""
        assert self.side is not None, "service_links() before open()"
        self.side.service_links(self.clock.ticks_us())

    # --- the armed run ------------------------------------------------------------
    def run(self, duration_s: float | None = None, on_tick: Callable[[float, object], None] | None = None,
            on_fault: Callable[[dict], None] | None = None) -> dict:
        """Armed run: start the controller and tick it in real time until the duration
        passes, a stop arrives, the controller faults or anything fails; always ends
        safe. ``on_tick(t_s, record)`` after each tick; ``on_fault(row)`` when the
        controller faults (host.lab_run.LabRun). Returns timing (timing.json's content)."""
        # no gc.collect() here: a collection pause without servicing the link would
        # trip the drive-silence watch; the collector is simply off during the run
        assert self.side is not None, "LabSession.run() before open()"
        rec = _made(self.rec, "the recorder")
        with StopSignals() as signals:
            harness = self._harness_still_there(signals)
            rt = realtime_grant(rec, self.lab.run["rt_priority"], self._locked)
            run = LabRun(self.clock, self.controller, self.side.fault_row, rec, on_tick, on_fault)
            stats, stopped_by = self._tick_safely(run, duration_s, signals, harness)
            timing = run.finish(stats, stopped_by, signals.received, rt)
            write_json_atomic(os.path.join(self.folder, "timing.json"), timing)
            write_json_atomic(os.path.join(self.folder, "summary.json"), lab_summary(self.lab, timing, duration_s))
            rec.flush()
        return timing

    def _harness_still_there(self, signals: StopSignals) -> int | None:
        """The pid of the harness that started us (HARNESS_PID_ENV), or None; a harness
        gone before the run makes it safe and raises RuntimeError."""
        harness = harness_pid()
        if harness is not None and not end_with_parent(harness):
            _made(self.rec, "the recorder").event(0.0, "stop", reason="harness %d gone before the run" % harness)
            safe_uninterruptibly(signals, self.safe)
            raise RuntimeError("the harness (pid %d) that started this run is gone" % harness)
        return harness

    def _tick_safely(self, run: LabRun, duration_s: float | None, signals: StopSignals,
                     harness: int | None) -> tuple:
        """Start ``run`` and tick it in real time; safe and back to normal scheduling on
        every way out. Returns (the runner's PeriodStats, None), or (None, the signal's
        name) for a stop that came before the runner's own guard was up."""
        try:
            # the first tick must see a fresh sample: service the link until one arrives
            fresh = self._wait(lambda: self.meas.valid
                               and ticks_diff(self.clock.ticks_us(), self.meas.stamp_us) < 2000, 0.2, drive=True)
            if not fresh:
                _made(self.rec, "the recorder").event(0.0, "no_fresh_sample")
            run.begin()
            return run_realtime(_made(self.loop, "the control loop"), self.lab.control.tick_period_us, duration_s,
                                on_tick=run.tick, signals=signals, watch=lambda: self._watch(harness, run), watch_every=10), None
        except StopRequested as stop:
            run.t0_monotonic_s = time.monotonic()
            return None, str(stop)
        finally:
            safe_uninterruptibly(signals, self.safe)
            # at once, before the recording is written: our heartbeat pauses from here on
            safe_uninterruptibly(signals, self.end_supervision)
            drop_realtime()

    def _watch(self, harness: int | None, run: LabRun | None = None) -> str | None:
        """Reason to end the run now, or None (see run_realtime's ``watch``)."""
        reason = run.end_reason() if run is not None else None
        if reason:
            return reason
        if harness is not None and parent_gone(harness):
            return "harness %d gone" % harness
        port = _made(self.drive, "the drive client").port
        if getattr(port, "link_errors_in_row", 0) >= LINK_GONE_ERRORS:
            return "CAN link gone: %s" % (port.last_error,)
        return None

