"""The lab session: the real EPOS2 over a python-can adapter and the real Arduino over
pyserial, with the controller running in real time on this PC.

``LabSession(lab_config, folder)``: ``open()`` the ports, ``preflight()`` before any
torque (drive identity, NMT state, mode and heartbeat by commissioning; the brake's
READY and a test engage/release), then ``run()`` (explicitly armed by the caller) and
``close()``. Every way out of ``run`` ends in the safe state with the recording flushed.
"""

import os
import threading
import time

import can

from firmware.brake.client import BrakeClient, BrakeConfig, wait_ready
from firmware.clock import MonotonicClock
from firmware.controller import HopController
from firmware.epos2.client import DONE, Epos2Client, Epos2Config, commission
from firmware.loop import ControlLoop
from firmware.measurement import Measurement
from firmware.states import FAULT, fault_name, state_name
from firmware.ticks import ticks_diff
from host.recording import RunRecorder, write_json_atomic
from host.ports.can_port import CanBusPort
from host.ports.serial_port import RecordingBytePort, SerialBytePort
from host.realtime import run_realtime


class PreflightError(RuntimeError):
    """A pre-flight check failed; ``report`` lists every check with its result."""

    def __init__(self, report):
        self.report = report
        failed = [r for r in report if not r[1]]
        super().__init__("; ".join("%s: %s" % (r[0], r[2]) for r in failed))


class LabSession:
    """Ports, clients and loop of one lab run (see module docstring)."""

    def __init__(self, lab, folder, clock=None):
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
        self.loop = None
        self.rec = None

    def open(self):
        c = self.lab.can
        os.makedirs(self.folder, exist_ok=True)
        kwargs = {}
        if c["interface"] == "slcan":
            kwargs["sleep_after_open"] = 0
        self.bus = can.Bus(interface=c["interface"], channel=c["channel"], bitrate=c["bitrate"], **kwargs)
        self.can_log = can.Logger(os.path.join(self.folder, "can.log"))
        cfg = self.lab.control
        d = self.lab.drive
        self.drive = Epos2Client(CanBusPort(self.bus, recorder=self.can_log), Epos2Config(
            node_id=c["node_id"], gear=cfg.gear_ratio, kt_Nm_per_A=cfg.torque_constant_Nm_per_A,
            current_limit_mA=cfg.current_limit_mA, heartbeat_ms=d["heartbeat_ms"],
            heartbeat_timeout_us=d["heartbeat_timeout_us"], tpdo_timeout_us=d["tpdo_timeout_us"],
            output_current_mA=d["output_current_mA"], continuous_current_mA=d["continuous_current_mA"],
            master_heartbeat_ms=d["master_heartbeat_ms"],
            master_heartbeat_timeout_ms=d["master_heartbeat_timeout_ms"],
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
        ready = wait_ready(self.brake, self.clock, self.meas, idle=self._sleep)
        report.append(("brake READY", ready, self.brake.fault_name()))

        def poll_brake(now):
            self.brake.poll(now, self.meas)
            self._sleep()

        r = commission(self.drive, self.clock, self.meas, poll=poll_brake)
        report.append(("drive commissioning (identity, NMT, current mode -3, output current limit, PDOs, "
                       "heartbeat)",
                       r == DONE, self.drive.error_text()))
        if r == DONE:
            self.meas.reset()  # only a TPDO sent after commissioning counts
            ok = self._wait(lambda: self.meas.valid, 0.5, drive=True)
            report.append(("drive TPDO1 arriving", ok, "statusword 0x%04X" % self.meas.statusword))
        if ready and test_brake:
            for engage in (1, 0):
                self.brake.command(self.clock.ticks_us(), engage)
                ok = self._wait(lambda: self.brake.in_place and not self.brake.fault, 1.0, drive=r == DONE)
                report.append(("brake test %s" % ("engage" if engage else "release"), ok, self.brake.fault_name()))
        self.rec.event(0.0, "preflight", report=[list(x) for x in report])
        if not all(x[1] for x in report):
            self.safe()
            raise PreflightError(report)
        return report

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
                    f = {"t_s": round(t_s, 6), "fault": fault_name(rec.fault),
                         "detail": "0x%X" % self.controller.fault_detail,
                         "drive": self.drive.error_text(), "brake": self.brake.fault_name()}
                    faults.append(f)
                    self.rec.event(t_s, "fault", **f)
                last[0] = rec.state
            if on_tick is not None:
                on_tick(t_s, rec)

        # no gc.collect() here: a collection pause without servicing the link would
        # trip the drive-silence watch; the collector is simply off during the run
        # the first tick must see a fresh sample: service the link until one arrives
        fresh = self._wait(lambda: self.meas.valid and ticks_diff(self.clock.ticks_us(), self.meas.stamp_us) < 2000,
                           0.2, drive=True)
        if not fresh:
            self.rec.event(0.0, "no_fresh_sample")
        t0 = self.clock.ticks_us()
        t0_monotonic_s = time.monotonic()
        self.controller.start()
        self.rec.event(0.0, "start", state=state_name(self.controller.state))
        try:
            stats = run_realtime(self.loop, self.lab.control.tick_period_us, duration_s, on_tick=tick)
        finally:
            self.safe()
        timing = stats.summary()
        timing["t0_monotonic_s"] = t0_monotonic_s
        timing["faults"] = faults
        timing["hops"] = self.controller.hops
        write_json_atomic(os.path.join(self.folder, "timing.json"), timing)
        return timing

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
        for closer in (getattr(self.rec, "close", None), getattr(self.can_log, "stop", None),
                       getattr(self.brake_port, "close", None), getattr(self._brake_log, "close", None)):
            if closer is not None:
                try:
                    closer()
                except Exception:
                    pass
        if self.bus is not None:
            self.bus.shutdown()


class _KeepAlive:
    """Services a LabSession's links from a thread every 2 ms (see keep_alive)."""

    def __init__(self, session):
        self.session = session
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lab-keep-alive", daemon=True)
        self.error = None

    def _run(self):
        while not self._stop.wait(0.002):
            try:
                self.session._service()
            except Exception as e:  # reported by __exit__; the links are made safe there
                self.error = e
                return

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(timeout=1.0)
        if self.error is not None:
            self.session.safe()
            raise RuntimeError("link service failed while waiting to arm: %s" % self.error)
        return False
