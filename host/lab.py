"""The lab session: the real EPOS2 over a python-can adapter and the real Arduino over
pyserial, with the controller running in real time on this PC.

``LabSession(lab_config, folder)``: ``open()`` the ports, ``preflight()`` before any
torque (drive-side supervision configured; the drive's motor and sensor setup against
the lab file, every mismatch named; drive identity, NMT state, mode and heartbeat by
commissioning; the brake's READY and a test engage/release), then ``run()`` (explicitly
armed by the caller) and ``close()``. Every way out of ``run`` ends in the safe state
with the recording flushed.

Long module: the session's open, pre-flight, arm, run and safe path share its devices,
its recorder and its stop signals.
"""

import os
import sys
import time

import can

from firmware.brake.client import BrakeClient, BrakeConfig, wait_ready
from firmware.clock import MonotonicClock
from firmware.controller import HopController
from firmware.epos2.client import DONE, Epos2Client, Epos2Config, commission
from firmware.loop import ControlLoop
from firmware.measurement import Measurement
from firmware.states import FAULT, IDLE, state_name
from firmware.ticks import ticks_diff
from host.drive_setup import read_drive_setup, setup_detail, setup_mismatches
from host.fault_event import fault_event
from host.recording import RunRecorder, write_json_atomic
from host.ports.can_open import StampedRecorder, open_bus
from host.ports.can_port import CanBusPort
from host.ports.serial_port import RecordingBytePort, SerialBytePort
from host.keep_alive import KeepAlive as _KeepAlive
from host.realtime import (StopRequested, StopSignals, drop_realtime, end_with_parent, parent_gone,
                           request_realtime, run_realtime, safe_uninterruptibly)

# set by a harness that starts this controller (hil/realtime.py): its pid, so that the
# controller ends when the harness dies (parent-death signal plus a pid check)
HARNESS_PID_ENV = "ROBBIT_HARNESS_PID"
# consecutive CAN link failures (port gone, adapter unplugged, pty closed) that end a
# run: the drive's own heartbeat consumer has made it safe long before
LINK_GONE_ERRORS = 100


class PreflightError(RuntimeError):
    """A pre-flight check failed; ``report`` lists every check with its result."""

    def __init__(self, report):
        self.report = report
        failed = [r for r in report if not r[1]]
        super().__init__("; ".join("%s: %s" % (r[0], r[2]) for r in failed))


class LabSession:
    """Ports, clients and loop of one lab run (see module docstring).

    ``allow_unsupervised``: arm even when the drive is not told to watch this PC
    (drive.master_heartbeat_ms = 0): a dead PC then leaves the drive at its last
    current. Only by explicit request; logged loudly (events.jsonl, stderr)."""

    def __init__(self, lab, folder, clock=None, allow_unsupervised=False):
        self.allow_unsupervised = allow_unsupervised
        self.lab = lab
        self.folder = folder
        self.clock = clock or MonotonicClock()
        self.meas = Measurement()
        self.bus = None
        self.can_log = None
        self.drive = None
        self.brake = None
        self.brake_port = None
        self._brake_log = None
        self.controller = HopController(lab.control)
        self.servo_travel_us = None  # measured by the pre-flight engage test
        self.loop = None
        self.rec = None

    def open(self):
        # lock the memory before any link has a deadline: mlockall faults in every page
        # of the process at once, which takes long enough (tens of ms in a big process)
        # to trip the drive's consumer of our heartbeat if it ran after commissioning.
        # Real-time scheduling from here on too: pre-flight and commissioning have
        # deadlines (SDO answers, the brake's heartbeat, the drive's watch of ours), and
        # a loaded host let them pass (issue 16: SDO timeouts, "brake heartbeat lost");
        # every wait there sleeps, so it takes little of the real-time budget
        self._locked = request_realtime(self.lab.run["rt_priority"], self.lab.run["lock_memory"])
        c = self.lab.can
        os.makedirs(self.folder, exist_ok=True)
        self.bus = open_bus(dict(c, options=self.lab.can_options))
        self.can_log = StampedRecorder(can.Logger(os.path.join(self.folder, "can.log")), c["channel"])
        cfg = self.lab.control
        d = self.lab.drive
        self.drive = Epos2Client(CanBusPort(self.bus, recorder=self.can_log), Epos2Config(
            node_id=c["node_id"], gear=cfg.gear_ratio, kt_Nm_per_A=cfg.torque_constant_Nm_per_A,
            current_limit_mA=cfg.current_limit_mA, heartbeat_ms=d["heartbeat_ms"],
            heartbeat_timeout_us=d["heartbeat_timeout_us"], tpdo_timeout_us=d["tpdo_timeout_us"],
            output_current_mA=d["output_current_mA"], continuous_current_mA=d["continuous_current_mA"],
            master_heartbeat_ms=d["master_heartbeat_ms"],
            master_heartbeat_timeout_ms=d["master_heartbeat_timeout_ms"],
            abort_connection_option=d["abort_connection_option"], sdo_timeout_us=d["sdo_timeout_ms"] * 1000,
            required_output_current_mA=abs(cfg.current_mA)))
        b = self.lab.brake
        self._brake_log = open(os.path.join(self.folder, "brake_link.log"), "w", buffering=1, encoding="utf-8")
        self.brake_port = SerialBytePort(b["port"], baudrate=b["baudrate"])
        self.brake = BrakeClient(RecordingBytePort(self.brake_port, clock=self.clock, max_records=0,
                                                   stream=self._brake_log),
                                 BrakeConfig(ready_timeout_us=int(b["ready_timeout_s"] * 1e6)))
        self.rec = RunRecorder(self.folder, with_plant=False)
        self.loop = ControlLoop(self.clock, self.controller, self.drive, self.brake, self.meas,
                                overrun_us=int(self.lab.run["overrun_ms"] * 1000))
        return self

    def _sleep(self, _now=None):
        time.sleep(0.0005)

    def preflight(self, test_brake=True):
        """Bring the devices up and check them; raises PreflightError with the report.

        The brake comes first (an Uno resets when its port opens and needs a while);
        then the drive is commissioned while the brake link is kept polled, and from
        then on the drive link is serviced in every wait, so that the drive's heartbeat
        consumer never sees the controller fall silent."""
        report = []
        d = self.lab.drive
        supervised = d["master_heartbeat_ms"] > 0
        if supervised:
            report.append(("drive-side supervision", True, "the drive consumes this PC's heartbeat every %d ms, "
                           "timeout %d ms, reaction 0x6007 = %d" % (d["master_heartbeat_ms"],
                                                                     d["master_heartbeat_timeout_ms"],
                                                                     d["abort_connection_option"])))
        elif self.allow_unsupervised:
            warning = ("WARNING: drive-side supervision OFF by explicit override (drive.master_heartbeat_ms = 0): "
                       "if this PC dies the drive keeps its last current")
            sys.stderr.write(warning + "\n")
            self.rec.event(0.0, "unsupervised_override", warning=warning)
            report.append(("drive-side supervision", True, "OVERRIDDEN: " + warning))
        else:
            report.append(("drive-side supervision", False, "drive.master_heartbeat_ms = 0: the drive would not notice "
                           "a dead PC; set it > 0 (default 10) or pass --allow-unsupervised-drive"))
        ready = wait_ready(self.brake, self.clock, self.meas, idle=self._sleep)
        report.append(("brake READY", ready, self.brake.fault_name()))

        def poll_brake(now):
            self.brake.poll(now, self.meas)
            self._sleep()

        try:
            values = read_drive_setup(self.drive, self.clock, self.meas, poll=poll_brake)
        except RuntimeError as e:
            values = None
            report.append(("drive motor and sensor setup", False, str(e)))
        if values is not None:
            bad = setup_mismatches(values, d, abs(self.lab.control.current_mA))
            report.append(("drive motor and sensor setup", not bad, setup_detail(values, bad)))
        if not all(x[1] for x in report):
            r = None  # nothing is enabled on a drive that fails the checks above
        else:
            r = commission(self.drive, self.clock, self.meas, poll=poll_brake)
        report.append(("drive commissioning (identity, NMT, current mode -3, output current limit, PDOs, "
                       "heartbeat, enabled state confirmed by TPDO1)",
                       r == DONE, self.drive.error_text() if r is not None else "not attempted"))
        if r == DONE:
            self.meas.reset()  # only a TPDO sent after commissioning counts
            ok = self._wait(lambda: self.meas.valid, 0.5, drive=True)
            report.append(("drive TPDO1 arriving", ok, "statusword 0x%04X" % self.meas.statusword))
        if ready and test_brake:
            for engage in (1, 0):
                self.brake.command(self.clock.ticks_us(), engage)
                ok = self._wait(lambda: self.brake.in_place and not self.brake.fault, 1.0, drive=r == DONE)
                report.append(("brake test %s" % ("engage" if engage else "release"), ok, self.brake.fault_name()))
                if engage and ok:
                    report.append(self._servo_latency())
        self.rec.event(0.0, "preflight", report=[list(x) for x in report])
        if not all(x[1] for x in report):
            self.safe()
            raise PreflightError(report)
        return report

    def _servo_latency(self):
        """The servo's travel, from the board's own times of the engage test (ACK: the
        pulse that starts the move; IN_PLACE: the block in the gap): the speed hold's
        first estimate of when the block may be in (it learns it again every hop)."""
        travel_us = ticks_diff(self.brake.in_place_board_us, self.brake.ack_board_us)
        ok = 0 < travel_us < 1000000
        if ok:
            self.controller.set_servo_travel(travel_us)
        self.servo_travel_us = travel_us if ok else None
        return ("servo travel ACK to IN_PLACE %.1f ms (board clock)" % (travel_us * 1e-3), ok,
                "given to the speed hold" if self.controller.hold is not None else "speed hold off")

    def _wait(self, cond, timeout_s, drive):
        start = self.clock.ticks_us()
        while ticks_diff(self.clock.ticks_us(), start) < timeout_s * 1e6:
            if drive:
                self._service()
            else:
                self.brake.poll(self.clock.ticks_us(), self.meas)
            if cond():
                return True
            time.sleep(0.001)
        return False

    def keep_alive(self):
        """A context manager servicing both links (zero current, SYNC, master heartbeat,
        brake pings) from a thread while the operator decides whether to arm."""
        return _KeepAlive(self)

    def link_problem(self):
        """What went wrong on a link since pre-flight (e.g. while waiting to arm), or None."""
        if self.drive.fault:
            return "the drive link faulted (%s)" % self.drive.error_text()
        if self.brake.fault:
            return "the brake link faulted (%s)" % self.brake.fault_name()
        return None

    def _service(self):
        now = self.clock.ticks_us()
        self.drive.read(now, self.meas)
        self.drive.write(now, 0)
        self.brake.poll(now, self.meas)

    def run(self, duration_s=None, on_tick=None):
        """Armed run: start the controller and tick it in real time until the duration
        passes, a stop arrives or anything fails; always ends safe. Returns timing."""
        faults = []
        last = [None]

        def tick(rec):
            t_s = ticks_diff(rec.t_us, t0) * 1e-6
            self.rec.tick(t_s, rec)
            if rec.state != last[0]:
                if rec.state == FAULT:
                    f = fault_event(t_s, rec.fault, self.controller.fault_detail, self.brake.fault_name(),
                                    drive=self.drive.error_text())
                    faults.append(f)
                    self.rec.event(t_s, "fault", **f)
                last[0] = rec.state
            if on_tick is not None:
                on_tick(t_s, rec)

        # no gc.collect() here: a collection pause without servicing the link would
        # trip the drive-silence watch; the collector is simply off during the run
        with StopSignals() as signals:
            harness = _harness_pid()
            if harness is not None and not end_with_parent(harness):
                self.rec.event(0.0, "stop", reason="harness %d gone before the run" % harness)
                safe_uninterruptibly(signals, self.safe)
                raise RuntimeError("the harness (pid %d) that started this run is gone" % harness)
            rt = request_realtime(self.lab.run["rt_priority"], lock_memory=False)
            locked = getattr(self, "_locked", None) or {"memory_locked": False, "errors": []}
            rt["memory_locked"] = locked["memory_locked"]
            rt["errors"] += [e for e in locked["errors"] if e not in rt["errors"]]
            if rt["errors"]:
                rt.setdefault("how_to_grant", locked.get("how_to_grant"))
            self.rec.event(0.0, "realtime", **rt)
            if rt["errors"]:
                sys.stderr.write("robbit run: running without real-time scheduling (%s); %s\n"
                                 % ("; ".join(rt["errors"]), rt["how_to_grant"]))
            stats = None
            stopped_by = None
            t0 = self.clock.ticks_us()
            try:
                # the first tick must see a fresh sample: service the link until one arrives
                fresh = self._wait(lambda: self.meas.valid
                                   and ticks_diff(self.clock.ticks_us(), self.meas.stamp_us) < 2000, 0.2, drive=True)
                if not fresh:
                    self.rec.event(0.0, "no_fresh_sample")
                t0 = self.clock.ticks_us()
                t0_monotonic_s = time.monotonic()
                # with the speed hold, the pin probe first (armed: it turns the flywheel slowly
                # onto a pin), then the hops: started between ticks once the probe is back in IDLE
                probing = [self.controller.find_pins()]
                if probing[0]:
                    self.rec.event(0.0, "pin_probe")
                else:
                    self.controller.start()
                    self.rec.event(0.0, "start", state=state_name(self.controller.state), t0_ticks_us=t0,
                                   t0_monotonic_s=t0_monotonic_s)
                user_tick = tick

                def probe_tick(rec):
                    user_tick(rec)
                    if probing[0] and self.controller.state == IDLE:
                        probing[0] = False
                        t_s = ticks_diff(rec.t_us, t0) * 1e-6
                        hold = self.controller.hold
                        self.controller.start()
                        self.rec.event(t_s, "start", state=state_name(self.controller.state),
                                       pins_known=bool(hold.pin_known), servo_travel_ms=hold.travel_us * 1e-3)

                stats = run_realtime(self.loop, self.lab.control.tick_period_us, duration_s, on_tick=probe_tick,
                                     signals=signals, watch=lambda: self._watch(harness))
            except StopRequested as stop:  # arrived before the runner's own guard was up
                t0_monotonic_s = time.monotonic()
                reason = str(stop)
                stopped_by = str(stop)
            finally:
                safe_uninterruptibly(signals, self.safe)
                drop_realtime()
            if stats is not None:
                reason = stats.stop_reason
            t_end = ticks_diff(self.clock.ticks_us(), t0) * 1e-6
            self.rec.event(t_end, "stop", reason=reason or "duration", signals=list(signals.received))
            timing = stats.summary() if stats is not None else {"ticks": 0, "stopped_by": stopped_by}
            timing["t0_monotonic_s"] = t0_monotonic_s
            timing["t0_ticks_us"] = t0
            timing["faults"] = faults
            timing["hops"] = self.controller.hops
            timing["stop_reason"] = reason or "duration"
            if stats is not None:
                rt["loop"] = stats.loop  # spin, CPU share against rt_throttle, missed deadlines
            timing["realtime"] = rt
            write_json_atomic(os.path.join(self.folder, "timing.json"), timing)
            write_json_atomic(os.path.join(self.folder, "summary.json"), self._summary(timing, duration_s))
            self.rec.flush()
        return timing

    def _summary(self, timing, duration_s):
        """summary.json of a lab run: what ran and how it ended (the robot's own position
        is not observed; a measured distance is added by ``robbit report --distance-m``)."""
        c = self.lab.control
        return {"kind": "lab", "clock": "realtime", "runtime": "cpython", "motor_torque_Nm": c.motor_torque_Nm,
                "gear_ratio": c.gear_ratio,
                "impulse_limit_Nms": c.impulse_limit_Nms, "duration_s": duration_s,
                "hops": self.controller.hops, "faults": timing["faults"], "stopped_by": timing.get("stopped_by"),
                "can": {"interface": self.lab.can["interface"], "channel": self.lab.can["channel"],
                        "bitrate_bit_per_s": self.lab.can["bitrate"]},
                "brake_port": self.lab.brake["port"]}

    def _watch(self, harness):
        """Reason to end the run now, or None (see run_realtime's ``watch``)."""
        if harness is not None and parent_gone(harness):
            return "harness %d gone" % harness
        port = self.drive.port
        if getattr(port, "link_errors_in_row", 0) >= LINK_GONE_ERRORS:
            return "CAN link gone: %s" % (port.last_error,)
        return None

    def safe(self):
        """Torque zero, drive disabled, brake released; never raises."""
        if self.loop is None:
            return
        try:
            self.loop.safe()
        except Exception as e:  # the safe path must not stop at the first broken device
            if self.rec is not None:
                self.rec.event(0.0, "safe_error", error="%s: %s" % (type(e).__name__, e))

    def close(self):
        self.safe()
        drop_realtime()
        for closer in (getattr(self.rec, "close", None), getattr(self.can_log, "stop", None),
                       getattr(self.brake_port, "close", None), getattr(self._brake_log, "close", None)):
            if closer is not None:
                try:
                    closer()
                except Exception:
                    pass
        if self.bus is not None:
            self.bus.shutdown()


def _harness_pid():
    """The pid of the harness that started this controller (see HARNESS_PID_ENV), or None."""
    text = os.environ.get(HARNESS_PID_ENV, "")
    return int(text) if text.isdigit() else None
