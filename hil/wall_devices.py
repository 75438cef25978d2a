"""The emulated robot on the wall clock, as the lab PC sees the real one: the drive
behind an emulated LAWICEL USB-CAN adapter (``SlcanAdapter`` on a pseudo-terminal), the
brake board behind another pty (``hil.realtime_brake``), the plant stepped to the
monotonic clock.

Both wall-clock harnesses drive it: the real-time HIL (hil/realtime.py: it writes the
lab configuration, starts ``robbit run`` and measures) and the rehearsal rig
(hil/rig.py: whoever opens the ports is the controller). ``WallDevices.step(now)`` is
one plant step: the controller's frames to the drive (through the injected faults),
the brake's block to the plant, the drive (and with it the physics) advanced to
``now``, the drive's frames back, and, with a recorder attached, the plant and hop rows.
"""

from __future__ import annotations

import logging
import time
from typing import Any, Iterable, Sequence

from atomic_io import atomic_write
from firmware.config import ControllerConfig
from firmware.epos2 import cia402
from hil.lockstep import controller_config
from hil.realtime_brake import brake_board_failure, realtime_brake_board
from hil.robot import SimulatedRobot, drive_config
from hil.scenario import Scenario
from sim_plant.slcan_adapter import SlcanAdapter

log = logging.getLogger(__name__)

# the harness serving the emulated drive stalled for up to 155 ms under load while the
# controller commissioned (issue 16): the canopen library's SDO timeout, not the lab's 100 ms
EMULATED_DRIVE_SDO_TIMEOUT_MS = 300

Frame = tuple[int, bytes]
Event = tuple[str, str]  # (kind, text): what a step saw, for its driver to report


def toml_text(sections: dict[str, dict[str, Any]]) -> str:
    """Sections of plain values (bool, str, int, float) as TOML text."""
    import json

    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        return json.dumps(v) if isinstance(v, str) else repr(v)

    return "".join("[%s]\n%s\n" % (name, "".join("%s = %s\n" % (k, value(v)) for k, v in fields.items()))
                   for name, fields in sections.items())


def write_lab_toml(path: str, sections: dict[str, dict[str, Any]]) -> None:
    """Write ``sections`` (see toml_text) to ``path`` atomically."""
    with atomic_write(path, "w") as f:
        f.write(toml_text(sections))


class _Now:
    """``rig.time.us`` for the faults: microseconds of rig time."""

    def __init__(self) -> None:
        self.us = 0


class _CtlBus:
    """The controller's side of the rig's bus as the faults see it (bus_off: nothing
    passes either way)."""

    off = False

    def take_off(self) -> None:
        self.off = True

    def put_on(self) -> None:
        self.off = False


class _DriveSide:
    """The controller's drive client as the faults see it: its node id only (the rig's
    drive is node 1, as written into the lab configuration)."""

    class config:
        node_id = 1


class _FaultView:
    """What a ``hil.faults.Fault`` touches, for the wall-clock robot (the lock-step
    rig's names: drive_emu, brake_emu, shaft, plant, cfg, period_us, time.us, sc,
    ctl_bus, drive.config.node_id)."""

    drive = _DriveSide

    def __init__(self, devices: WallDevices) -> None:
        self.sc = devices.sc
        self.drive_emu = devices.drive_emu
        self.brake_emu = devices.brake.emu
        self.shaft = devices.shaft
        self.plant = devices.plant
        self.cfg = devices.cfg
        self.period_us = devices.cfg.tick_period_us
        self.time = _Now()
        self.ctl_bus = _CtlBus()


class FaultRouting:
    """The injected faults of a wall-clock run: when they start and clear, and the CAN
    frames they drop, delay or duplicate on their way (see ``hil.faults``).

    Faults start ``fault_at_s`` [s] after the controller's first torque command and,
    when all are transient, clear after the longest duration. Their hooks run under
    ``lock`` (the brake board's: its thread steps the board the faults touch).
    """

    def __init__(self, faults: Sequence[Any], fault_at_s: float, view: _FaultView, lock: Any) -> None:
        self.faults = list(faults)
        self.fault_at_s = fault_at_s
        self.view = view
        self.lock = lock
        self.injected_at_s: float | None = None
        self.cleared = False
        self._delayed: list[tuple[float, bool, int, bytes]] = []  # (due_s, to_drive, can_id, data)
        for f in self.faults:
            f.rig = view
            if hasattr(f, "arm"):  # start-up faults lie in wait from the first frame
                f.arm(view)

    def update(self, now: float, torque_at_s: float | None) -> list[Event]:
        """Start the faults when due, tick them, clear them when over; the events."""
        if not self.faults or self.cleared:
            return []
        events = []
        if self.injected_at_s is None:
            if torque_at_s is None or now < torque_at_s + self.fault_at_s:
                return []
            self.injected_at_s = now
            self._set_active(True)
            events.append(("inject", self._names()))
        with self.lock:
            for f in self.faults:
                if hasattr(f, "tick"):
                    f.tick(self.view)
        if all(f.transient for f in self.faults) and now >= self.injected_at_s + max(f.duration_s for f in self.faults):
            self.cleared = True
            self._set_active(False)
            events.append(("clear", self._names()))
        return events

    def _set_active(self, active: bool) -> None:
        with self.lock:
            for f in self.faults:
                f.active = active
                if active:
                    f.start(self.view)
                else:
                    f.stop(self.view)

    def _names(self) -> str:
        return ", ".join(f.name for f in self.faults)

    def route(self, now: float, to_drive: bool, frames: Iterable[Frame]) -> list[Frame]:
        """``frames`` one way (``to_drive``: from the controller) at ``now`` [s]: the
        ones delayed until now first, then what the active faults let through at once."""
        if not self.faults:
            return list(frames)
        ready = self._due(now, to_drive) if self._delayed else []
        for can_id, data in frames:
            ready.extend(self._route(now, to_drive, can_id, data))
        return ready

    def _route(self, now: float, to_drive: bool, can_id: int, data: bytes) -> list[Frame]:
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

    def _due(self, now: float, to_drive: bool) -> list[Frame]:
        due = [(c, b) for t, td, c, b in self._delayed if t <= now and td == to_drive]
        if due:
            self._delayed = [x for x in self._delayed if not (x[0] <= now and x[1] == to_drive)]
        return due


class WallDevices:
    """The simulated robot of ``sc`` behind its slcan pty (``adapter.path``) and brake
    pty (``brake.path``), stepped by its driver to the wall clock (see module doc).

    ``faults``: ``hil.faults.Fault`` objects, injected through ``FaultRouting``.
    ``torque_at_s``: rig time [s] of the controller's first torque command (None
    before). ``brake_failed``: what ended the brake board (a simulator that died),
    once a step saw it. Raises StartUpError (``--brake-board avr`` cannot run here)
    and whatever else building the brake board raises, leaving nothing open.
    """

    def __init__(self, sc: Scenario, faults: Sequence[Any] = (), fault_at_s: float = 1.5) -> None:
        self.sc = sc
        self.control = controller_config(sc)
        self.cfg = ControllerConfig(**self.control)
        self.adapter = SlcanAdapter()
        try:  # the python twin or the AVR image (sc.brake_board); StartUpError names the fix
            self.brake = realtime_brake_board(sc)
        except Exception:
            self.adapter.close()
            raise
        drive = drive_config(sc, self.cfg.gear_ratio, self.cfg.torque_constant_Nm_per_A)
        self.robot = SimulatedRobot(sc, self.brake, drive)
        self.plant, self.shaft, self.drive_emu = self.robot.plant, self.robot.shaft, self.robot.drive
        self.view = _FaultView(self)
        self.faults = FaultRouting(faults, fault_at_s, self.view, self.brake.lock)
        self.torque_at_s: float | None = None
        self.brake_failed: str | None = None
        self.hops = 0  # brake engagements so far
        self.samples: list[tuple[float, float]] = []  # (t [s], x [m]) of each plant row recorded
        self._rec: Any = None
        self._next_row_s = 0.0
        self._adapter_open = False

    def record_to(self, rec: Any) -> None:
        """Append plant rows (at the scenario's plant rate) and hop rows to ``rec``'s
        ``plant`` and ``hops`` tables (a ``host.recording.RunRecorder``) from now on."""
        self._rec = rec

    def step(self, now: float) -> list[Event]:
        """One plant step at rig time ``now`` [s]; returns the (kind, text) events:
        inject / clear (faults), brake (its board failed), controller (the CAN adapter
        opened or closed), torque (the controller's first torque command)."""
        self.view.time.us = int(now * 1e6)
        events = self.faults.update(now, self.torque_at_s)
        if self.brake_failed is None and self.brake.error is not None:
            self.brake_failed = brake_board_failure(self.brake)
            events.append(("brake", "the brake board failed, its port is gone: %s" % self.brake_failed))
        emu = self.drive_emu
        for can_id, data in self.faults.route(now, True, self.adapter.recv_frames()):
            emu.notify(can_id, data, now)
        self.robot.set_block(self.brake.block_inserted)  # the board thread's latest: no wait on its lock
        emu.advance(now)
        for can_id, data in self.faults.route(now, False, [(c, b) for _, c, b in emu.take_frames()]):
            self.adapter.send_frame(can_id, data)
        self._watch_controller(now, events)
        self._record(now)
        return events

    def _watch_controller(self, now: float, events: list[Event]) -> None:
        if self.adapter.is_open != self._adapter_open:  # the controller opened / closed the CAN adapter
            self._adapter_open = self.adapter.is_open
            events.append(("controller", "CAN adapter %s" % ("opened" if self._adapter_open else "closed")))
        emu = self.drive_emu
        if self.torque_at_s is None and emu.state == cia402.OPERATION_ENABLED and emu.setpoint_mA != 0:
            self.torque_at_s = now
            events.append(("torque", "the controller commands torque: hopping"))

    def _record(self, now: float) -> None:
        rec = self._rec
        if rec is not None and now >= self._next_row_s:
            self._next_row_s += 1.0 / self.sc.plant_rate_hz
            rec.plant.append(self.robot.plant_row(now))
            self.samples.append((now, self.plant.x))
        for n, e in self.robot.new_engagements():
            self.hops = n
            if rec is not None:
                rec.hops.append((n, e.t_s, e.ideal_impulse_Nms, self.sc.impulse_limit_Nms, e.rel_speed_before_rad_s))

    def status(self, now: float) -> str:
        """One line: rig time, drive state, current, flywheel speed, hops, distance."""
        return ("rig t %7.2f s  drive %-18s  current %6.0f mA  flywheel %6.1f rad/s  hops %3d  x %.3f m" % (
            now, cia402.state_name(self.drive_emu.state),
            self.drive_emu.current_mA, self.plant.rel_speed_rad_s, self.hops, self.plant.x))

    def close(self) -> None:
        """Close the CAN adapter's pty and the brake board's (each even if the other fails)."""
        for closer in (self.adapter.close, self.brake.close):
            try:
                closer()
            except OSError as e:  # already gone with its peer: nothing left to release
                log.debug("closing %s: %s", closer, e)


class WallPacer:
    """Steps of ``step_s`` [s] on the monotonic clock from its creation.

    ``resync_behind_s``: when a step is due more than that long ago (the machine was
    busy), the next ones count from now instead of racing to catch up; None: always
    catch up (the real-time HIL: its plant time is the wall clock's).
    """

    def __init__(self, step_s: float, resync_behind_s: float | None = None) -> None:
        self.step_s = step_s
        self.resync_behind_s = resync_behind_s
        self.t0 = time.monotonic()
        self._next = self.t0

    def elapsed(self) -> float:
        """Seconds since the start, now."""
        return time.monotonic() - self.t0

    def wait(self) -> float:
        """Sleep until the next step is due; returns its time [s since the start]."""
        self._next += self.step_s
        delay = self._next - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        elif self.resync_behind_s is not None and delay < -self.resync_behind_s:
            self._next = time.monotonic()
        return time.monotonic() - self.t0
