"""The rehearsal rig: the emulated robot as the lab PC sees the real one.

The EPOS2 emulator sits behind an emulated LAWICEL USB-CAN adapter (``SlcanAdapter``
on a pseudo-terminal), the Arduino brake emulator on another pseudo-terminal, and the
rigid-body plant is stepped to the wall clock. ``lab_sections()`` gives the lab
configuration that points ``robbit run`` at them; the controller is whatever opens
those ports -- normally the very same interactive ``robbit run`` used in the lab.

Faults from ``hil.faults`` are injected ``fault_at_s`` after the controller first
commands torque (the start of its hopping phase), at the device or bus level, as in
the lock-step harness; transient ones clear after their duration.
"""

import random
import time

from firmware.config import ControllerConfig
from firmware.epos2 import cia402
from hil.faults import make_fault
from hil.lockstep import PlantShaft, controller_config
from hil.scenario import ScenarioError, make_shape
from hil.realtime import EMULATED_DRIVE_SDO_TIMEOUT_MS
from hil.realtime_brake import brake_board_failure, realtime_brake_board
from sim_plant.epos2_emulator import EmulatorConfig, Epos2Emulator
from sim_plant.physics import Plant, RobotParams
from sim_plant.slcan_adapter import SlcanAdapter

# faults that need the lock-step rig's own controller-side objects
RIG_UNSUPPORTED = {}


class _Now:
    """``rig.time.us`` for the faults: microseconds of rig time."""

    def __init__(self):
        self.us = 0


class _CtlBus:
    """The controller's side of the rig's bus as the faults see it (bus_off: nothing
    passes either way)."""

    off = False

    def take_off(self):
        self.off = True

    def put_on(self):
        self.off = False


class _DriveSide:
    """The controller's drive client as the faults see it: its node id only (the rig's
    drive is node 1, as written into the lab configuration)."""

    class config:
        node_id = 1


class _FaultView:
    """What a ``hil.faults.Fault`` touches, for the rig (the lock-step rig's names)."""

    drive = _DriveSide

    def __init__(self, rig):
        self.drive_emu = rig.drive_emu
        self.brake_emu = rig.brake.emu
        self.shaft = rig.shaft
        self.plant = rig.plant
        self.cfg = rig.cfg
        self.period_us = rig.cfg.tick_period_us
        self.time = _Now()
        self.ctl_bus = _CtlBus()


def toml_text(sections):
    """Sections of plain values as TOML text."""
    import json

    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        return json.dumps(v) if isinstance(v, str) else repr(v)

    return "".join("[%s]\n%s\n" % (name, "".join("%s = %s\n" % (k, value(v)) for k, v in fields.items()))
                   for name, fields in sections.items())


def ask_realtime_priority(priority=10):
    """SCHED_FIFO for this process (the plant loop and, started after, the brake
    thread): the emulated robot keeps its timing however busy the PC is. Returns a
    short text of what was granted."""
    import os

    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return "SCHED_FIFO priority %d" % priority
    except (AttributeError, OSError) as e:
        return "normal scheduling (SCHED_FIFO refused: %s; grant it with an rtprio limit in " \
               "/etc/security/limits.conf)" % (getattr(e, "strerror", None) or e)


def check_faults(names, fault_at_s, duration_s=None):
    """ScenarioError for a name the rig cannot inject or a time after the run's end."""
    for name in names:
        make_fault_or_error(name)
        if name in RIG_UNSUPPORTED:
            raise ScenarioError("fault %s cannot be injected into the rig: %s" % (name, RIG_UNSUPPORTED[name]))
    if names and duration_s is not None and fault_at_s >= duration_s:
        raise ScenarioError("fault at %.3f s is not before the run's end (%.3f s): it would never be injected; "
                            "lower the fault time or lengthen the run" % (fault_at_s, duration_s))


def make_fault_or_error(name, seed=0):
    try:
        return make_fault(name, seed)
    except ValueError as e:
        raise ScenarioError(str(e)) from None


class EmulatedRobot:
    """Plant, drive behind an slcan pty, brake behind a serial pty (see module doc)."""

    def __init__(self, sc, faults=(), fault_at_s=1.5, step_s=1e-3):
        sc.validate()
        check_faults(faults, fault_at_s)
        self.sc = sc
        self.step_s = step_s
        rng = random.Random(sc.seed)
        self.plant = Plant(params=RobotParams(), shape=make_shape(sc.shape), dt_s=sc.plant_dt_s)
        st = self.plant.state_dict()
        st["phi_R"] = st["phi"] + rng.uniform(0.0, 6.283185307179586)
        self.plant.set_state(st)
        self.shaft = PlantShaft(self.plant)
        self.control = controller_config(sc)
        self.cfg = ControllerConfig(**self.control)
        self.drive_emu = Epos2Emulator(shaft=self.shaft, config=EmulatorConfig(substep_s=sc.drive_substep_s,
                                                                                 encoder_lines=1024))
        self.adapter = SlcanAdapter()
        try:  # the python twin or the AVR image (sc.brake_board); StartUpError names the fix
            self.brake = realtime_brake_board(sc)
        except Exception:
            self.adapter.close()
            raise
        self.brake_failed = None  # what ended the brake board (a simulator that died), once seen
        self.view = _FaultView(self)
        self.faults = [make_fault_or_error(n, sc.seed) for n in faults]
        self.fault_at_s = fault_at_s
        for f in self.faults:
            f.rig = self.view
            if hasattr(f, "arm"):  # start-up faults lie in wait from the first frame
                f.arm(self.view)
        self.torque_at_s = None  # rig time of the controller's first torque command
        self.injected_at_s = None
        self.cleared = False
        self._delayed = []  # (due_s, to_drive, can_id, data)
        self._t0 = None
        self._seen_hops = 0
        self._adapter_open = False

    def lab_sections(self, record="runs", display_hz=5.0):
        """The lab configuration (sections of lab.toml) that points at this rig."""
        return {
            "can": {"interface": "slcan", "channel": self.adapter.path, "bitrate": 1000000, "node_id": 1},
            "brake": {"port": self.brake.path, "baudrate": 115200},
            # heartbeat supervision on, both ways, as on the robot; the rig shares a PC that
            # is no real-time host, where a 35 ms gap in the drive's heartbeat is load, not a
            # lost drive: the consumers wait 100 ms here, the drive 200 ms for ours (lab
            # defaults: 35 ms, TPDO 20 ms, 50 ms), and an SDO answer as long as in the
            # real-time HIL (the lab's: 100 ms)
            "drive": {"heartbeat_ms": 10, "heartbeat_timeout_us": 100000, "tpdo_timeout_us": 100000,
                      "master_heartbeat_ms": 10, "master_heartbeat_timeout_ms": 200,
                      "encoder_pulses": self.drive_emu.cfg.encoder_lines,
                      "sdo_timeout_ms": EMULATED_DRIVE_SDO_TIMEOUT_MS},
            "control": dict(self.control),
            "run": {"duration_s": self.sc.duration_s, "record": record, "display_hz": display_hz,
                    # a shared PC is no real-time host: a 20 ms stall is an overrun here
                    "overrun_ms": 20.0},
        }

    # -- the bus, with the injected faults ---------------------------------------------
    def _route(self, now, to_drive, can_id, data):
        if self.view.ctl_bus.off:
            return []
        out = [(0.0, can_id, data)]
        for f in self.faults:
            if f.active:
                out = [(d + d2, c2, b2) for d, c, b in out
                       for d2, c2, b2 in (f.to_drive(now, c, b) if to_drive else f.to_controller(now, c, b))]
        ready = []
        for d, c, b in out:
            if d <= 0.0:
                ready.append((c, b))
            else:
                self._delayed.append((now + d, to_drive, c, b))
        return ready

    def _due(self, now, to_drive):
        due = [(c, b) for t, td, c, b in self._delayed if t <= now and td == to_drive]
        if due:
            self._delayed = [x for x in self._delayed if not (x[0] <= now and x[1] == to_drive)]
        return due

    def _faults(self, now):
        if not self.faults or self.cleared:
            return []
        events = []
        if self.injected_at_s is None:
            if self.torque_at_s is None or now < self.torque_at_s + self.fault_at_s:
                return []
            self.injected_at_s = now
            with self.brake.lock:
                for f in self.faults:
                    f.active = True
                    f.start(self.view)
            events.append(("inject", ", ".join(f.name for f in self.faults)))
        with self.brake.lock:
            for f in self.faults:
                if hasattr(f, "tick"):
                    f.tick(self.view)
        if all(f.transient for f in self.faults) and now >= self.injected_at_s + max(f.duration_s for f in self.faults):
            self.cleared = True
            with self.brake.lock:
                for f in self.faults:
                    f.active = False
                    f.stop(self.view)
            events.append(("clear", ", ".join(f.name for f in self.faults)))
        return events

    def step(self, now):
        """One plant step at rig time ``now`` [s]; returns a list of (kind, text) events."""
        self.view.time.us = int(now * 1e6)
        events = self._faults(now)
        if self.brake_failed is None and self.brake.error is not None:
            self.brake_failed = brake_board_failure(self.brake)
            events.append(("brake", "the brake board failed, its port is gone: %s" % self.brake_failed))
        emu = self.drive_emu
        frames = self._due(now, True) if self._delayed else []
        for can_id, data in self.adapter.recv_frames():
            frames.extend(self._route(now, True, can_id, data) if self.faults else [(can_id, data)])
        for can_id, data in frames:
            emu.notify(can_id, data, now)
        block = self.brake.block_inserted  # the board thread's latest: no wait on its lock
        self.plant.set_block(block)
        emu.advance(now)
        out = [(c, b) for _, c, b in emu.take_frames()]
        if self.faults:
            routed = self._due(now, False) if self._delayed else []
            for c, b in out:
                routed.extend(self._route(now, False, c, b))
            out = routed
        for c, b in out:
            self.adapter.send_frame(c, b)
        if self.adapter.is_open != self._adapter_open:  # the controller opened / closed the CAN adapter
            self._adapter_open = self.adapter.is_open
            events.append(("controller", "CAN adapter %s" % ("opened" if self._adapter_open else "closed")))
        if self.torque_at_s is None and emu.state == cia402.OPERATION_ENABLED and emu.setpoint_mA != 0:
            self.torque_at_s = now
            events.append(("torque", "the controller commands torque: hopping"))
        while self._seen_hops < len(self.plant.engagement_details):
            self._seen_hops += 1
        return events

    def status(self, now):
        """One line: rig time, drive state, flywheel speed, hops, distance."""
        return ("rig t %7.2f s  drive %-18s  current %6.0f mA  flywheel %6.1f rad/s  hops %3d  x %.3f m" % (
            now, cia402.state_name(self.drive_emu.state),
            self.drive_emu.current_mA, self.plant.rel_speed_rad_s, self._seen_hops, self.plant.x))

    def serve(self, should_stop, on_event=None, on_status=None, status_every_s=1.0):
        """Step the plant to the wall clock until ``should_stop()``; returns rig time [s]."""
        t0 = time.monotonic()
        next_step = t0
        next_status = 0.0
        now = 0.0
        while not should_stop():
            next_step += self.step_s
            delay = next_step - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.1:
                next_step = time.monotonic()  # far behind (machine busy): do not race to catch up
            now = time.monotonic() - t0
            for kind, text in self.step(now):
                if on_event is not None:
                    on_event(now, kind, text)
            if on_status is not None and now >= next_status:
                next_status = now + status_every_s
                on_status(now, self.status(now))
        return now

    def close(self):
        for closer in (self.adapter.close, self.brake.close):
            try:
                closer()
            except OSError:
                pass
