"""A lock-step run's injected faults at work: when they start and end
(``FaultSchedule``), what they do to the frames between the controller and the drive
(``FrameRouter``) and what the run made of them (``FaultWatch``: the first detection,
the safe state, the operator's reset). One set serves the lock-step rig and the
board-firmware harness.

All of them start at ``at_us`` from the run's start and are cleared together once
each is transient and the longest has lasted its duration."""

from __future__ import annotations

from typing import Any

from firmware.states import FAULT


def _ms_since(t_us: int, injected_us: int | None) -> float:
    """``t_us`` as ms since the injection [us in, ms out, 0.1 ms]; a detection or a safe
    state is only noted after the injection."""
    assert injected_us is not None, "noted before the faults were injected"
    return round((t_us - injected_us) * 1e-3, 1)


class FaultSchedule:
    """``step(rig, t_rel_us)`` once per control tick, before the loop ticks; afterwards
    ``injected_us`` (None until the injection) and ``stopped`` (cleared) say where it is."""

    def __init__(self, running: list[Any], at_us: int) -> None:
        self.running = running
        self.at_us = at_us
        self.injected_us: int | None = None
        self.stopped = False

    def step(self, rig: Any, t_rel_us: int) -> None:
        """Inject, tick or clear the faults at ``t_rel_us`` [us from the run's start]."""
        running = self.running
        if running and self.injected_us is None and t_rel_us >= self.at_us:
            self.injected_us = t_rel_us
            for f in running:
                f.active = True
                f.rig = rig
                f.start(rig)
                rig.rec.event(t_rel_us * 1e-6, "inject", fault=f.name)
        if self.injected_us is not None and not self.stopped:
            for f in running:
                if hasattr(f, "tick"):
                    f.tick(rig)
            if all(f.transient for f in running) and t_rel_us >= self.injected_us + max(
                    f.duration_s for f in running) * 1e6:
                self.stopped = True
                for f in running:
                    f.active = False
                    f.stop(rig)
                    rig.rec.event(t_rel_us * 1e-6, "clear", fault=f.name)

    def report(self, rig: Any, first_fault: tuple[int, str] | None, safe_us: int | None, recovered: bool) -> None:
        """One row per running fault into ``rig.fault_report``: ``first_fault`` is
        (t_rel_us, name) of the first detection or None, ``safe_us`` when the safe state
        was reached (None: never), ``recovered`` whether the run hopped on after the reset."""
        injected_us = self.injected_us
        for f in self.running:
            row = {"fault": f.name, "expect": f.expect, "injected_s": None if injected_us is None
                   else round(injected_us * 1e-6, 6), "bound_ms": round(f.bound_s(rig) * 1e3, 1)}
            if first_fault is not None:
                row.update(detected=first_fault[1], detection_ms=_ms_since(first_fault[0], injected_us))
            else:
                row.update(detected=None, detection_ms=None)
            row["safe_ms"] = None if safe_us is None else _ms_since(safe_us, injected_us)
            row["recovered"] = recovered
            rig.fault_report.append(row)


class FaultWatch:
    """What a run made of its faults: the first controller fault after the injection
    (``first_fault``: (t_rel_us, name)), when the robot was first safe after it
    (``safe_us``), and the operator's reset once the faults have cleared and the robot
    is safe (``reset_due``, ``reset_done``). Times in us from the run's start."""

    RESET_WAIT_US = 0.2e6  # the operator resets this long after the longest fault ended

    def __init__(self, schedule: FaultSchedule, recover: bool) -> None:
        self.schedule = schedule
        self.recover = recover  # the scenario asks for the operator's reset
        self.first_fault: tuple[int, str] | None = None
        self.safe_us: int | None = None
        self.recovered_at_us: int | None = None
        self.hops_at_recovery: int | None = None

    def fault(self, rig: Any, t_rel_us: int, row: dict[str, Any]) -> None:
        """The controller entered FAULT: ``row`` (host.fault_event) into the run's
        faults and events; the first after the injection is the detection."""
        rig.faults.append(row)
        rig.rec.event(t_rel_us * 1e-6, "fault", **row)
        if self.first_fault is None and self.schedule.injected_us is not None:
            self.first_fault = (t_rel_us, row["fault"])

    def reset_due(self, rig: Any, t_rel_us: int) -> bool:
        """After a tick once the faults are in (``t_rel_us``: now): note when the robot
        is first safe after the detection; True when the operator's reset is due."""
        if self.safe_us is None and self.first_fault is not None and rig.safe_now():
            self.safe_us = t_rel_us
        s = self.schedule
        return (self.recover and s.stopped and self.first_fault is not None and self.recovered_at_us is None
                and self.safe_us is not None
                and t_rel_us >= s.injected_us + max(f.duration_s for f in s.running) * 1e6 + self.RESET_WAIT_US)

    def reset_done(self, hops_before: int, t_rel_us: int) -> None:
        """The operator's reset is through at ``t_rel_us``; the run had ``hops_before``
        brake commands before it."""
        self.hops_at_recovery = hops_before
        self.recovered_at_us = t_rel_us

    def report(self, rig: Any, hops: int, final_state: int | None) -> None:
        """The fault rows (``FaultSchedule.report``): recovered when the run was reset
        and hopped on (``hops`` brake commands in all) without ending in FAULT
        (``final_state``: the controller's last state; None: it recorded no tick)."""
        recovered = (self.recovered_at_us is not None and self.hops_at_recovery is not None
                     and hops > self.hops_at_recovery and final_state != FAULT)
        self.schedule.report(rig, self.first_fault, self.safe_us, recovered)


class FrameRouter:
    """The CAN link between the controller's adapter and the drive with the faults in
    it: each active fault may drop, change, multiply or delay a frame. Delayed frames
    wait here until their time. Frames are (can_id, data); times in us."""

    def __init__(self, faults: list[Any]) -> None:
        self.faults = faults
        self.delayed: list[tuple[int, bool, int, bytes]] = []  # (release_us, to_drive, can_id, data)

    def route(self, to_drive: bool, can_id: int, data: bytes, now_us: int) -> list[tuple[int, bytes]]:
        """The frames that one frame becomes at ``now_us``: those due now (the rest wait)."""
        out = [(0.0, can_id, data)]
        for f in self.faults:
            if f.active:
                nxt = []
                for d, cid, dat in out:
                    for d2, cid2, dat2 in (f.to_drive(now_us * 1e-6, cid, dat) if to_drive
                                           else f.to_controller(now_us * 1e-6, cid, dat)):
                        nxt.append((d + d2, cid2, dat2))
                out = nxt
        ready = []
        for d, cid, dat in out:
            if d <= 0.0:
                ready.append((cid, dat))
            else:
                self.delayed.append((now_us + int(round(d * 1e6)), to_drive, cid, dat))
        return ready

    def release(self, to_drive: bool, now_us: int) -> list[tuple[int, bytes]]:
        """The delayed frames of that direction whose time has come by ``now_us``."""
        if not self.delayed:
            return []
        due = [x for x in self.delayed if x[0] <= now_us and x[1] == to_drive]
        if due:
            self.delayed = [x for x in self.delayed if not (x[0] <= now_us and x[1] == to_drive)]
        return [(cid, dat) for _, _, cid, dat in due]
