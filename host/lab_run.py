"""The state of one armed lab run (``LabSession.run``): its start, the controller's last
state, the fault rows, the pin probe before the hops, and what timing.json says of it.

``LabRun.tick`` is the real-time runner's ``on_tick``: it records the tick, a fault row
(host.fault_event) when the controller enters FAULT, calls the caller's display, and
starts the hops once the pin probe is back in IDLE.
"""

from __future__ import annotations

import os
import sys
import time
from typing import TYPE_CHECKING, Any, Callable

from firmware.states import FAULT, IDLE, state_name
from firmware.ticks import ticks_diff
from host.fault_event import fault_words
from host.sched import request_realtime, with_locked_memory

if TYPE_CHECKING:  # parameter types only: importing this module stays as light as it was
    from firmware.controller import HopController, TickRecord
    from host.lab_config import LabConfig
    from host.ports.serial_port import MicrosecondClock
    from host.realtime import PeriodStats
    from host.recording import RunRecorder

# set by a harness that starts this controller (hil/realtime.py): its pid, so that the
# controller ends when the harness dies (parent-death signal plus a pid check)
HARNESS_PID_ENV = "ROBBIT_HARNESS_PID"


class LabRun:
    """One armed run of ``controller`` (a firmware.controller.HopController), recorded by
    ``rec`` (a host.recording.RunRecorder); ``fault_row(t_s, code)`` builds the fault
    row (host.controller_side.ControllerSide.fault_row). ``on_tick(t_s, record)``: the
    caller's per-tick hook (the live status line), ``t_s`` in s from the run's start;
    ``on_fault(row)``: told the fault row the moment the controller faults."""

    def __init__(self, clock: MicrosecondClock, controller: HopController, fault_row: Callable[[float, int], dict],
                 rec: RunRecorder,
                 on_tick: Callable[[float, object], None] | None = None,
                 on_fault: Callable[[dict], None] | None = None) -> None:
        self.clock = clock
        self.controller = controller
        self.fault_row = fault_row
        self.rec = rec
        self.on_tick = on_tick
        self.on_fault = on_fault
        self.faults: list[dict] = []  # the fault rows, as events.jsonl has them
        self.last_state: int | None = None
        self.probing = False  # the pin probe runs; the hops start when it is back in IDLE
        self.t0 = clock.ticks_us()  # the run's start [ticks us]; set again by begin()
        self.t0_monotonic_s: float | None = None  # the same instant on time.monotonic() [s]

    def t_s(self, t_us: int) -> float:
        """``t_us`` [ticks us] as s from the run's start."""
        return ticks_diff(t_us, self.t0) * 1e-6

    def begin(self) -> None:
        """The run starts now: with the speed hold the pin probe first (armed: it turns
        the flywheel slowly onto a pin), else the hops at once."""
        self.t0 = self.clock.ticks_us()
        self.t0_monotonic_s = time.monotonic()
        self.probing = bool(self.controller.find_pins())
        if self.probing:
            self.rec.event(0.0, "pin_probe")
        else:
            self.controller.start()
            self.rec.event(0.0, "start", state=state_name(self.controller.state), t0_ticks_us=self.t0,
                           t0_monotonic_s=self.t0_monotonic_s)

    def tick(self, record: TickRecord) -> None:
        """After each control tick (``record``: the controller's TickRecord)."""
        t_s = self.t_s(record.t_us)
        self.rec.tick(t_s, record)
        if record.state != self.last_state:
            if record.state == FAULT:
                self._fault(t_s, record)
            self.last_state = record.state
        if self.on_tick is not None:
            self.on_tick(t_s, record)
        if self.probing and self.controller.state == IDLE:
            self._start_after_probe(t_s)

    def _fault(self, t_s: float, record) -> None:
        row = self.fault_row(t_s, record.fault)
        self.faults.append(row)
        self.rec.event(t_s, "fault", **row)
        if self.on_fault is not None:
            self.on_fault(row)

    def end_reason(self) -> str | None:
        """Why the run must end now (a fault ends it: the controller has made the
        outputs safe), or None."""
        return "fault: %s" % fault_words(self.faults[0]) if self.faults else None

    def _start_after_probe(self, t_s: float) -> None:
        """The probe is back in IDLE: the hops start, between two ticks."""
        self.probing = False
        hold = self.controller.hold
        self.controller.start()
        self.rec.event(t_s, "start", state=state_name(self.controller.state), pins_known=bool(hold.pin_known),
                       servo_travel_ms=hold.travel_us * 1e-3)

    def finish(self, stats: PeriodStats | None, stopped_by: str | None, signals: list[str], realtime: dict) -> dict:
        """Record the stop and return timing.json's content. ``stats``: the runner's
        PeriodStats, or None when a stop (``stopped_by``, a signal's name) came before
        the runner's own guard was up; ``signals``: every stop signal received;
        ``realtime``: what the run was granted (request_realtime), which gets the
        runner's pacing figures."""
        reason = (stats.stop_reason if stats is not None else stopped_by) or "duration"
        self.rec.event(self.t_s(self.clock.ticks_us()), "stop", reason=reason, signals=list(signals))
        timing: dict[str, Any] = stats.summary() if stats is not None else {"ticks": 0, "stopped_by": stopped_by}
        timing["t0_monotonic_s"] = self.t0_monotonic_s
        timing["t0_ticks_us"] = self.t0
        timing["faults"] = self.faults
        timing["hops"] = self.controller.hops
        timing["stop_reason"] = reason
        if stats is not None:
            realtime["loop"] = stats.loop  # spin, CPU share against rt_throttle, missed deadlines
        timing["realtime"] = realtime
        return timing


def lab_summary(lab: LabConfig, timing: dict, duration_s: float | None) -> dict:
    """summary.json of a lab run of ``lab`` (a host.lab_config.LabConfig) from its
    ``timing`` (LabRun.finish): what ran and how it ended (the robot's own position is
    not observed; a measured distance is added by ``robbit report --distance-m``)."""
    c = lab.control
    return {"kind": "lab", "clock": "realtime", "runtime": "cpython", "motor_torque_Nm": c.motor_torque_Nm,
            "gear_ratio": c.gear_ratio, "impulse_limit_Nms": c.impulse_limit_Nms, "duration_s": duration_s,
            "hops": timing["hops"], "faults": timing["faults"], "stopped_by": timing.get("stopped_by"),
            "can": {"interface": lab.can["interface"], "channel": lab.can["channel"],
                    "bitrate_bit_per_s": lab.can["bitrate"]},
            "brake_port": lab.brake["port"]}


def harness_pid() -> int | None:
    """The pid of the harness that started this controller (see HARNESS_PID_ENV), or None."""
    text = os.environ.get(HARNESS_PID_ENV, "")
    return int(text) if text.isdigit() else None


def realtime_grant(rec: RunRecorder, rt_priority: int, locked: dict | None) -> dict:
    """Real-time scheduling (SCHED_FIFO ``rt_priority``) for the run's thread, with what
    the session's open() got of locked memory (``locked``); recorded in ``rec``, and
    said on stderr when anything was refused."""
    rt = with_locked_memory(request_realtime(rt_priority, lock_memory=False), locked)
    rec.event(0.0, "realtime", **rt)
    if rt["errors"]:
        sys.stderr.write("robbit run: running without real-time scheduling (%s); %s\n"
                         % ("; ".join(rt["errors"]), rt["how_to_grant"]))
    return rt
