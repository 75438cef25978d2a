"""Lock-step HIL with the board's whole firmware: ``firmware.board.main`` (brake READY,
EPOS2 commissioning, the control loop with controller, clients and recorder) runs as
on the board, on CPython (``--runtime board``) or inside MicroPython (``--runtime
micropython``), and this harness relays what crosses its ports at their virtual times.

Per board wait at virtual time t (one control period):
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

import time

import can

from firmware.board.main import PHASE_CONTROL, REASON_NAMES
from firmware.brake.codes import fault_name as brake_fault_name
from firmware.epos2 import cia402
from firmware.states import FAULT, fault_name, state_name
from firmware.ticks import ticks_diff
from hil.fault_schedule import FaultSchedule
from hil.summary import hop_count, summarize
from host.fault_event import fault_event
from host.board_relay import FLAG_BUS_OFF, INTERRUPT_CLOSE, LocalBoard, MicroPythonBoard

START_UP_LIMIT_S = 20.0  # virtual time a boot may take before the harness gives up
_RX_BUF = 512


class BoardStartUpError(RuntimeError):
    """The board's firmware ended its start-up without reaching the control loop."""


class _Record:
    """A tick record from its nine ints (the fields RunRecorder.tick reads)."""

    __slots__ = ("t_us", "state", "velocity_rpm", "statusword", "motor_torque_uNm", "current_mA", "brake",
                 "impulse_uNms", "fault")

    def set(self, row):
        (self.t_us, self.state, self.velocity_rpm, self.statusword, self.motor_torque_uNm, self.current_mA,
         self.brake, self.impulse_uNms, self.fault) = row
        return self


def board_config(rig):
    """The board file configuration of the scenario: the controller's keyword arguments
    and the drive's heartbeat consumer as the lock-step run sets it up."""
    d = rig.drive.config
    return {"controller": dict(rig.cfg_kwargs),
            "drive": {"master_heartbeat_ms": d.master_heartbeat_ms,
                      "master_heartbeat_timeout_ms": d.master_heartbeat_timeout_ms}}


class BoardHarness:
    """Runs a LockstepRig's scenario with the board firmware instead of its clients.

    ``session``: a MicroPythonSession for ``runtime == 'micropython'``, else None."""

    def __init__(self, rig, session=None, trace_heap=False):
        self.rig = rig
        self.session = session
        self.trace_heap = trace_heap
        self.heap = []  # MicroPython heap figures of each boot (trace_heap)
        self.config = board_config(rig)
        self.board = None
        self.boots = 0
        self.last = None  # the latest BoardReply
        self.steps = 0
        self.cost_us = []  # per control tick inside the firmware (the runtime's clock)
        self.alloc_bytes = []  # per control tick, heap allocated by the firmware (MicroPython)
        self._rx = bytearray(_RX_BUF)
        self._rec = _Record()

    # -- the board -------------------------------------------------------------------
    def boot(self, ticks=None):
        """A new board run at the current virtual time (power-up or operator reset)."""
        self.shutdown()
        rig = self.rig
        if self.session is not None:
            self.board = MicroPythonBoard(self.session, self.config, rig.clock.now, ticks, trace_heap=self.trace_heap)
        else:
            self.board = LocalBoard(self.config, rig.clock.now, ticks)
        self.boots += 1
        self.last = None

    def shutdown(self):
        """End a board run still going (its safe frames are relayed) and forget it."""
        if self.board is not None and self.last is not None and self.last.alive:
            self._step(INTERRUPT_CLOSE)
        if isinstance(self.board, MicroPythonBoard):
            if self.trace_heap:
                self.heap.append(self.board.heap())
            self.board.close()
        self.board = None

    def runtime_label(self):
        """'micropython', or 'board' for the board firmware on CPython."""
        return "micropython" if self.session is not None else "board"

    def alive(self):
        return self.board is not None and (self.last is None or self.last.alive)

    def _step(self, interrupt=0):
        rig = self.rig
        frames = []
        recv = rig.ctl_bus.recv
        msg = recv(0)
        while msg is not None:
            frames.append((msg.arbitration_id, bytes(msg.data)))
            msg = recv(0)
        n = rig.brake_port.readinto(self._rx)
        data = bytes(self._rx[:n]) if n > 0 else b""  # a vanished port: the board hears silence
        flags = FLAG_BUS_OFF if getattr(rig.ctl_bus, "off", False) else 0
        r = self.board.step(rig.clock.now, flags, interrupt, frames, data)
        self.steps += 1
        if r.frames and not (flags & FLAG_BUS_OFF):
            send, message = rig.ctl_bus.send, can.Message
            for can_id, payload in r.frames:
                send(message(arbitration_id=can_id, data=bytearray(payload), is_extended_id=False))
        if r.data:
            rig.brake_port.write(r.data, len(r.data))
        if r.ticks and r.alive:  # a control tick (the run's ending, safe state included, is not one)
            self.cost_us.append(r.cost_us)
            self.alloc_bytes.append(r.alloc_bytes)
        self.last = r
        return r

    def _advance(self, r):
        """Devices to the board's next wait (one period in lock-step)."""
        rig = self.rig
        rig._pump_devices()
        dt = ticks_diff(r.deadline, rig.clock.now) if r.alive else rig.period_us
        if dt != rig.period_us:
            raise RuntimeError("board waited %d us, not one period (%d us)" % (dt, rig.period_us))
        rig.time.advance(dt)

    def start_up(self, ticks=None):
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
                rig.rec.event(rig.time.us * 1e-6, "devices_ready", boot=self.boots)
                self._advance(r)
                return
            self._advance(r)
        raise BoardStartUpError("board not in its control loop after %.1f s" % START_UP_LIMIT_S)

    def _start_up_with_faults(self, ticks):
        rig = self.rig
        startup = [f for f in rig.faults_in if f.expect == "startup"]
        for f in startup:
            f.arm(rig)
        try:
            self.start_up(ticks)
        except BoardStartUpError as e:
            if not startup:
                raise
            rig.fault_report.append({"fault": startup[0].name, "startup_error": str(e),
                                     "torque_applied": rig.drive_emu.state == cia402.OPERATION_ENABLED})
            rig.rec.event(0.0, "startup_failed", error=str(e))
            if not all(f.transient for f in startup):
                raise
            self.start_up(ticks)  # the operator retries: the refusal was transient
            rig.fault_report[-1]["recovered"] = True

    # -- the run -----------------------------------------------------------------------
    def run(self, progress=None):
        rig, sc = self.rig, self.rig.sc
        wall0 = time.perf_counter()
        n_ticks = int(round(sc.duration_s * 1e6 / rig.period_us))
        self._start_up_with_faults(n_ticks + 1)
        rig.t0_us = rig.time.us
        rig._eng_seen = len(rig.plant.engagement_details)
        rig.rec.event(0.0, "start", state=state_name(0), runtime=self.runtime_label())
        at_us = int(round(sc.fault_at_s * 1e6))
        running = [f for f in rig.faults_in if f.expect != "startup"]
        schedule = FaultSchedule(running, at_us)
        injected_us = safe_us = first_fault = None
        stopped = False
        rig.recovered_at_us = None
        hops_at_recovery = None
        last_state = None
        rec = self._rec
        total_hops = 0
        wall_hop0 = time.perf_counter()
        for k in range(n_ticks + 1):
            t_rel_us = rig.time.us - rig.t0_us
            schedule.step(rig, t_rel_us)
            injected_us, stopped = schedule.injected_us, schedule.stopped
            r = None
            if self.alive():
                r = self._step()
                for row in r.ticks:
                    out = rec.set(row)
                    rig.rec.tick(t_rel_us * 1e-6, out)
                    if out.state != last_state:
                        if out.state == FAULT:
                            o = r.outcome or {}
                            fault = fault_event(t_rel_us * 1e-6, out.fault, o.get("detail", 0),
                                                brake_fault_name(o.get("brake_fault", 0)))
                            rig.faults.append(fault)
                            rig.rec.event(t_rel_us * 1e-6, "fault", **fault)
                            if first_fault is None and injected_us is not None:
                                first_fault = (t_rel_us, fault["fault"])
                        last_state = out.state
                if not r.alive:
                    o = r.outcome
                    total_hops += o["hops"]
                    rig.rec.event(t_rel_us * 1e-6, "board_ended", reason=REASON_NAMES[o["reason"]],
                                  ticks=o["ticks"], safe_state_sent=bool(o["safed"]))
            rig._record_plant(t_rel_us)
            if k == n_ticks:
                break
            rig._pump_devices()
            rig.time.advance(rig.period_us)
            if injected_us is not None and safe_us is None and first_fault is not None and rig.safe_now():
                safe_us = rig.time.us - rig.t0_us
            if (sc.recover and stopped and first_fault is not None and rig.recovered_at_us is None
                    and safe_us is not None and not self.alive() and rig.time.us - rig.t0_us >= injected_us + max(
                        f.duration_s for f in running) * 1e6 + 0.2e6):
                rig.rec.event((rig.time.us - rig.t0_us) * 1e-6, "reset")
                hops_at_recovery = total_hops
                self.start_up(None)  # the operator's reset: the board boots again
                last_state = None
                rig.recovered_at_us = rig.time.us - rig.t0_us
            if k % 100 == 0:
                rig.log_writer.flush()
                rig.rec.hops.flush()
            if progress is not None and k % 1000 == 0:
                progress(t_rel_us * 1e-6, sc.duration_s, rig.plant.x, total_hops)
        wall = time.perf_counter() - wall_hop0
        if self.alive():  # a rebooted board runs on until the harness ends it
            r = self._step(INTERRUPT_CLOSE)
            total_hops += r.outcome["hops"]
        self.shutdown()
        final_state = self.last.ticks[-1][1] if self.last is not None and self.last.ticks else last_state
        schedule.report(rig, first_fault, safe_us, rig.recovered_at_us is not None and hops_at_recovery is not None
                        and total_hops > hops_at_recovery and final_state != FAULT)
        eng = [(e.t_s - rig.t0_us * 1e-6, e.ideal_impulse_Nms, e.rel_speed_before_rad_s)
               for e in rig.plant.engagement_details if e.t_s >= rig.t0_us * 1e-6]
        hops = hop_count([e for e in rig.plant.engagement_details if e.t_s >= rig.t0_us * 1e-6],
                         rig.plant.flew_since_engagement)
        summary = summarize(rig.samples_t, rig.samples_x, eng, sc.impulse_limit_Nms, rig.faults, hops=hops, extra={
            "motor_torque_Nm": sc.motor_torque_Nm, "flywheel_torque_Nm": rig.cfg.flywheel_torque_Nm,
            "shape": sc.shape, "clock": sc.clock,
            "brake_board": getattr(sc, "brake_board", "python"),
            "seed": sc.seed, "brake_commands": total_hops, "runtime": self.runtime_label(),
            "brake_latency_compensation_ms": sc.brake_latency_ms,
            "can_frames": rig.tap.frames, "firmware": "board", "boots": self.boots,
        })
        if rig.fault_report:
            summary["fault_injection"] = rig.fault_report
        timing = {"wall_s": round(wall, 3), "realtime_factor": round(sc.duration_s / wall, 2) if wall > 0 else None,
                  "total_wall_s": round(time.perf_counter() - wall0, 3), "board_steps": self.steps}
        if self.cost_us:
            c = sorted(self.cost_us)
            timing.update(tick_cost_median_us=c[len(c) // 2], tick_cost_p99_us=c[(len(c) * 99) // 100])
        return summary, timing


def run_board_lockstep(sc, runtime=None, out_root="runs", folder=None, progress=False, plots=False,
                       log_writer="auto", harness_out=None, trace_heap=False):
    """Run scenario ``sc`` with the board firmware on ``runtime`` ('cpython' or
    'micropython'; None: from ``sc.runtime``, 'board' or 'micropython'); returns
    (folder, summary). The folder is written like
    ``hil.lockstep.run_lockstep``'s (summary.json, timing.json, the logs).
    ``harness_out``: a list that gets the BoardHarness (for its per-tick figures)."""
    import dataclasses
    import os

    from hil.lockstep import LockstepRig, record_run
    from host.recording import new_run_folder

    if runtime is None:
        runtime = {"board": "cpython", "micropython": "micropython"}.get(sc.runtime, sc.runtime)
    if runtime not in ("cpython", "micropython"):
        raise ValueError("board runtime must be cpython or micropython, got %r" % (runtime,))
    sc = sc.validate()
    wiring = dataclasses.replace(sc, runtime="cpython").validate()  # the rig's own clients stay idle
    session = None
    if runtime == "micropython":  # first: a missing interpreter leaves no empty run folder
        from host.micropython_runtime import MicroPythonSession

        session = MicroPythonSession(timeout_s=30.0)
    if folder is None:
        folder = new_run_folder(out_root, sc.label())
    else:
        os.makedirs(folder, exist_ok=True)
    try:
        rig = LockstepRig(wiring, folder, log_writer=log_writer)
    except BaseException:
        if session is not None:
            session.close()
        raise
    rig.sc = sc
    harness = BoardHarness(rig, session, trace_heap=trace_heap)
    if harness_out is not None:
        harness_out.append(harness)
    return record_run(rig, harness.run, folder, session, progress, plots)
