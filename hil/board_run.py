"""Lock-step HIL with the board's whole firmware: ``firmware.board.main`` (brake READY,
EPOS2 commissioning, the control loop with controller, clients and recorder) runs as
on the board, on CPython (``--runtime board``), inside MicroPython (``--runtime
micropython``) or inside MicroPython on an emulated Cortex-M (``--runtime mcu``, QEMU:
host/mcu_runtime.py), and this harness relays what crosses its ports at their virtual times.

The devices are the lock-step run's own: a ``hil.lockstep.LockstepRig`` (the robot of
hil.robot, the CAN bus pair, the brake link) whose controller and clients stay idle;
the harness relays instead. Per board wait at virtual time t (one control period):
  1. the frames the drive sent before t (from the controller's end of the python-can
     bus pair) and the bytes the brake board sent (through the recording byte port)
     go to the board, which runs to its next wait (a control tick once it is running);
  2. the frames it sent go onto the bus and its bytes to the brake emulator, both at t;
  3. the devices run to t + period exactly as in the lock-step run (hil/lockstep.py).
Both runtimes get the same integers in the same order, so the CAN log, the brake link
log and the tick records are the same byte for byte (tests/test_hil_board.py).

The board ends its run on a controller fault, in the safe state; an operator reset is
a reboot of the board (a new run: brake READY, commissioning, control), and so is the
operator's retry after a start-up refusal. Ticks are stamped from the first control
tick of the first boot.
"""

from __future__ import annotations

import os
import time
from typing import Any

import can

from firmware.board.main import PHASE_CONTROL, REASON_NAMES
from firmware.brake.codes import fault_name as brake_fault_name
from firmware.states import FAULT, state_name
from firmware.ticks import ticks_diff
from hil.fault_schedule import FaultWatch
from hil.lockstep import LockstepRig, Progress, record_run, run_timing
from hil.scenario import Scenario
from host.board_relay import FLAG_BUS_OFF, INTERRUPT_CLOSE, BoardReply, LocalBoard, MicroPythonBoard
from host.fault_event import fault_event
from host.recording import new_run_folder

START_UP_LIMIT_S = 20.0  # virtual time a boot may take before the harness gives up
_RX_BUF = 512
_BOARD_RUNTIMES = {"board": "cpython", "micropython": "micropython", "mcu": "mcu"}  # scenario runtime -> interpreter


class BoardStartUpError(RuntimeError):
    """The board's firmware ended its start-up without reaching the control loop."""


class _Record:
    """A tick record from its nine ints (the fields RunRecorder.tick reads)."""

    __slots__ = ("t_us", "state", "velocity_rpm", "statusword", "motor_torque_uNm", "current_mA", "brake",
                 "impulse_uNms", "fault")

    def set(self, row: tuple[int, ...]) -> _Record:
        (self.t_us, self.state, self.velocity_rpm, self.statusword, self.motor_torque_uNm, self.current_mA,
         self.brake, self.impulse_uNms, self.fault) = row
        return self


def board_config(rig: LockstepRig) -> dict[str, Any]:
    """The board file configuration of the scenario: the controller's keyword arguments
    and the drive's heartbeat consumer as the lock-step run sets it up."""
    d = rig.drive.config
    return {"controller": dict(rig.cfg_kwargs),
            "drive": {"master_heartbeat_ms": d.master_heartbeat_ms,
                      "master_heartbeat_timeout_ms": d.master_heartbeat_timeout_ms}}


class BoardHarness:
    """Runs a LockstepRig's scenario with the board firmware instead of its clients.

    ``session``: a MicroPythonSession for ``runtime == 'micropython'``, an McuSession
    for 'mcu', else None."""

    def __init__(self, rig: LockstepRig, session: Any = None, trace_heap: bool = False) -> None:
        self.rig = rig
        self.session = session
        self.trace_heap = trace_heap
        self.heap: list[Any] = []  # MicroPython heap figures of each boot (trace_heap)
        self.config = board_config(rig)
        self.board: LocalBoard | MicroPythonBoard | None = None
        self.boots = 0
        self.last: BoardReply | None = None  # the latest reply
        self.steps = 0
        self.cost_us: list[int] = []  # per control tick inside the firmware (the runtime's clock)
        self.alloc_bytes: list[int] = []  # per control tick, heap allocated by the firmware (MicroPython)
        self.heap_after_start: list[int] = []  # per boot on the emulated board: live heap once started [bytes]
        self.total_hops = 0  # brake commands of all boots so far
        self._last_state: int | None = None  # the controller state of the latest tick record
        self._rx = bytearray(_RX_BUF)
        self._rec = _Record()

    # -- the board -------------------------------------------------------------------
    def boot(self, ticks: int | None = None) -> None:
        """A new board run at the current virtual time (power-up or operator reset)."""
        self.shutdown()
        rig = self.rig
        if self.runtime_label() == "mcu":
            # the firmware imported on its own, between collections: compiled with the
            # relay's code, its import's transient copies leave no room in the ~140 KB heap
            self.session.exec("import gc\ngc.collect()\nimport firmware.board.relay\ngc.collect()\n")
        if self.session is not None:
            self.board = MicroPythonBoard(self.session, self.config, rig.clock.now, ticks, trace_heap=self.trace_heap)
        else:
            self.board = LocalBoard(self.config, rig.clock.now, ticks)
        self.boots += 1
        self.last = None

    def shutdown(self) -> None:
        """End a board run still going (its safe frames are relayed) and forget it."""
        if self.board is not None and self.last is not None and self.last.alive:
            self._step(INTERRUPT_CLOSE)
        if isinstance(self.board, MicroPythonBoard):
            if self.trace_heap:
                self.heap.append(self.board.heap())
            self.board.close()
            if self.runtime_label() == "mcu":
                # a reboot resets a board's heap: so does the emulated board (a heap
                # fragmented by the old run may not hold a second start-up)
                self.session.soft_reset()
        self.board = None

    def runtime_label(self) -> str:
        """'micropython', 'mcu' (the emulated Cortex-M), or 'board' for the board
        firmware on CPython."""
        if self.session is None:
            return "board"
        return getattr(self.session, "runtime", "micropython")

    def mcu_figures(self) -> dict[str, Any]:
        """summary.json's tick and heap figures on the emulated board (host/mcu_budget)."""
        from host.mcu_budget import summary_figures

        heap = None
        if self.heap:  # traced before every step (trace_heap), one entry per boot: the largest
            heap = {k: max(h[k] for h in self.heap) for k in ("live_max_bytes", "peak_bytes")}
        elif self.heap_after_start:  # once per boot: the live heap, plus the most one tick allocated
            live = max(self.heap_after_start)
            heap = {"live_max_bytes": live, "peak_bytes": live + max([0] + self.alloc_bytes)}
        return summary_figures(self.cost_us, self.session.heap_free_at_boot, heap)

    def alive(self) -> bool:
        return self.board is not None and (self.last is None or self.last.alive)

    def _step(self, interrupt: int = 0) -> BoardReply:
        rig, board, bus = self.rig, self.board, self.rig.ctl_bus
        assert board is not None and bus is not None  # a booted board, the rig's bus pair open
        frames = []
        recv = bus.recv
        msg = recv(0)
        while msg is not None:
            frames.append((msg.arbitration_id, bytes(msg.data)))
            msg = recv(0)
        n = rig.brake_port.readinto(self._rx)
        data = bytes(self._rx[:n]) if n > 0 else b""  # a vanished port: the board hears silence
        flags = FLAG_BUS_OFF if getattr(bus, "off", False) else 0
        r = board.step(rig.clock.now, flags, interrupt, frames, data)
        self.steps += 1
        if r.frames and not (flags & FLAG_BUS_OFF):
            send, message = bus.send, can.Message
            for can_id, payload in r.frames:
                send(message(arbitration_id=can_id, data=bytearray(payload), is_extended_id=False))
        if r.data:
            rig.brake_port.write(r.data, len(r.data))
        if r.ticks and r.alive:  # a control tick (the run's ending, safe state included, is not one)
            self.cost_us.append(r.cost_us)
            self.alloc_bytes.append(r.alloc_bytes)
        self.last = r
        return r

    def _advance(self, r: BoardReply) -> None:
        """Devices to the board's next wait (one period in lock-step)."""
        rig = self.rig
        rig.pump_devices()
        dt = ticks_diff(r.deadline, rig.clock.now) if r.alive else rig.period_us
        if dt != rig.period_us:
            raise RuntimeError("board waited %d us, not one period (%d us)" % (dt, rig.period_us))
        rig.time.advance(dt)

    def start_up(self, ticks: int | None = None) -> None:
        """Boot and relay until the first control tick is due; BoardStartUpError if the
        board ends its start-up (the outcome says why) or takes too long."""
        rig = self.rig
        self.boot(ticks)
        for _ in range(int(START_UP_LIMIT_S * 1e6 / rig.period_us)):
            r = self._step()
            if not r.alive:
                o = r.outcome
                raise BoardStartUpError("board start-up failed: %s%s" % (
                    REASON_NAMES[o["reason"]],
                    ", brake: %s" % brake_fault_name(o["brake_fault"]) if o["brake_fault"] else ""))
            if r.phase == PHASE_CONTROL:
                if self.runtime_label() == "mcu" and not self.trace_heap:  # one collection, between ticks
                    self.heap_after_start.append(self.session.heap_in_use())
                rig.rec.event(rig.time.us * 1e-6, "devices_ready", boot=self.boots)
                self._advance(r)
                return
            self._advance(r)
        raise BoardStartUpError("board not in its control loop after %.1f s" % START_UP_LIMIT_S)

    # -- the run -----------------------------------------------------------------------
    def run(self, progress: Progress | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
        """Start-up (its faults armed; a retry is a reboot), the hopping phase, the
        board's end; returns (summary, timing) as ``LockstepRig.run`` does."""
        rig, sc = self.rig, self.rig.sc
        wall0 = time.perf_counter()
        n_ticks = int(round(sc.duration_s * 1e6 / rig.period_us))
        self.total_hops, self._last_state = 0, None
        rig.start_up_with_faults(lambda: self.start_up(n_ticks + 1), BoardStartUpError)
        rig.begin_hopping()
        rig.rec.event(0.0, "start", state=state_name(0), runtime=self.runtime_label())
        watch = rig.fault_watch()
        wall = self._hop(watch, n_ticks, progress)
        final_state = self._end()  # first: the board's last hops count too
        watch.report(rig, self.total_hops, final_state)
        summary = rig.summary(self.runtime_label(), self.total_hops, firmware="board", boots=self.boots)
        if self.runtime_label() == "mcu":
            summary.update(self.mcu_figures())
        return summary, self._timing(wall, wall0)

    def _hop(self, watch: FaultWatch, n_ticks: int, progress: Progress | None) -> float:
        """``n_ticks`` + 1 board waits from t0 (a board that ended waits no more), each
        but the last followed by the devices' exchange; returns the wall time [s]."""
        rig, sc = self.rig, self.rig.sc
        schedule = watch.schedule
        wall0 = time.perf_counter()
        for k in range(n_ticks + 1):
            t_rel_us = rig.time.us - rig.t0_us
            schedule.step(rig, t_rel_us)
            if self.alive():
                self._control_step(watch, t_rel_us)
            rig.record_plant(t_rel_us)
            if k == n_ticks:
                break
            rig.pump_devices()
            rig.time.advance(rig.period_us)
            if (schedule.injected_us is not None and watch.reset_due(rig, rig.time.us - rig.t0_us)
                    and not self.alive()):
                self._reset(watch)
            if k % 100 == 0:
                rig.flush_logs()
            if progress is not None and k % 1000 == 0:
                progress(t_rel_us * 1e-6, sc.duration_s, rig.plant.x, self.total_hops)
        return time.perf_counter() - wall0

    def _control_step(self, watch: FaultWatch, t_rel_us: int) -> None:
        """One board wait at ``t_rel_us``: its tick records, the controller's faults in
        them, and the board's end if it ended its run."""
        rig = self.rig
        r = self._step()
        for row in r.ticks:
            out = self._rec.set(row)
            rig.rec.tick(t_rel_us * 1e-6, out)
            if out.state != self._last_state:
                self._last_state = out.state
                if out.state == FAULT:
                    o = r.outcome or {}
                    watch.fault(rig, t_rel_us, fault_event(t_rel_us * 1e-6, out.fault, o.get("detail", 0),
                                                           brake_fault_name(o.get("brake_fault", 0))))
        if not r.alive:
            o = r.outcome
            self.total_hops += o["hops"]
            rig.rec.event(t_rel_us * 1e-6, "board_ended", reason=REASON_NAMES[o["reason"]],
                          ticks=o["ticks"], safe_state_sent=bool(o["safed"]))

    def _reset(self, watch: FaultWatch) -> None:
        """The operator's reset: the board boots again."""
        rig = self.rig
        rig.rec.event((rig.time.us - rig.t0_us) * 1e-6, "reset")
        hops = self.total_hops
        self.start_up(None)
        self._last_state = None
        watch.reset_done(hops, rig.time.us - rig.t0_us)

    def _end(self) -> int | None:
        """End the board's run (a rebooted board runs on until the harness ends it);
        returns the controller's final state."""
        if self.alive():
            r = self._step(INTERRUPT_CLOSE)
            self.total_hops += r.outcome["hops"]
        self.shutdown()
        last = self.last
        return last.ticks[-1][1] if last is not None and last.ticks else self._last_state

    def _timing(self, wall: float, wall0: float) -> dict[str, Any]:
        extra: dict[str, Any] = {"board_steps": self.steps}
        if self.cost_us:
            c = sorted(self.cost_us)
            extra.update(tick_cost_median_us=c[len(c) // 2], tick_cost_p99_us=c[(len(c) * 99) // 100])
        return run_timing(self.rig.sc.duration_s, wall, wall0, **extra)


def run_board_lockstep(sc: Scenario, runtime: str | None = None, out_root: str = "runs", folder: str | None = None,
                       progress: bool = False, plots: bool = False, log_writer: str = "auto",
                       harness_out: list[BoardHarness] | None = None,
                       trace_heap: bool = False, mcu: str | None = None) -> tuple[str, dict[str, Any]]:
    """Run scenario ``sc`` with the board firmware on ``runtime`` ('cpython',
    'micropython' or 'mcu'; None: from ``sc.runtime``, 'board', 'micropython' or
    'mcu'); returns (folder, summary). The folder is written like
    ``hil.lockstep.run_lockstep``'s (summary.json, timing.json, the logs).
    ``harness_out``: a list that gets the BoardHarness (for its per-tick figures).
    ``mcu``: the QEMU machine for 'mcu' (host.mcu_image.MACHINES; None: its default)."""
    if runtime is None:
        runtime = _BOARD_RUNTIMES.get(sc.runtime, sc.runtime)
    if runtime not in ("cpython", "micropython", "mcu"):
        raise ValueError("board runtime must be cpython, micropython or mcu, got %r" % (runtime,))
    sc = sc.validate()
    session: Any = None  # a MicroPythonSession or an McuSession
    if runtime == "micropython":  # first: a missing interpreter leaves no empty run folder
        from host.micropython_runtime import MicroPythonSession

        session = MicroPythonSession(timeout_s=30.0)
    elif runtime == "mcu":
        from host.mcu_runtime import DEFAULT_MACHINE, McuSession

        session = McuSession(mcu or DEFAULT_MACHINE, timeout_s=60.0)
    if folder is None:
        folder = new_run_folder(out_root, sc.label())
    else:
        os.makedirs(folder, exist_ok=True)
    try:
        rig = LockstepRig(sc, folder, log_writer=log_writer)  # its own controller and clients stay idle
    except BaseException:
        if session is not None:
            session.close()
        raise
    harness = BoardHarness(rig, session, trace_heap=trace_heap)
    if harness_out is not None:
        harness_out.append(harness)
    return record_run(rig, harness.run, folder, session, progress, plots)
