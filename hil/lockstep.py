"""Lock-step HIL: the unchanged controller hops the simulated Robbit (hil.robot) through
the emulated EPOS2 (CANopen over a python-can bus pair) and the emulated Arduino brake
(our serial protocol over an in-process byte port), in virtual time.

Per control tick at virtual time t:
  1. the control loop ticks: read (the TPDO sampled at t - period) -> update -> write
     (RPDO1 current setpoint, SYNC; brake command bytes);
  2. the drive emulator takes the frames at t and answers the SYNC with a TPDO sampled
     at t; the brake board runs to t, its servo moves the block in the plant;
  3. the drive emulator runs its current loop to t + period, stepping the plant's
     shaft (the physics runs in its own substeps of plant_dt_s inside).
Nothing runs on a thread and nothing reads the wall clock except the progress line, so
the same scenario and seed give the same recording byte for byte. The tick loop is
one compiled module (sim_plant.accel) with the devices' exchange: few cross-module
calls in the hot path.

Long module: the rig's wiring, start-up, pin probe, tick loop and summary share the
rig's state; the robot, the faults' bookkeeping and the bus are modules of their own.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from typing import Any, Callable

import can

from firmware.brake.client import BrakeConfig
from firmware.clock import VirtualClock
from firmware.config import ControllerConfig
from firmware.controller import HopController
from firmware.epos2 import cia402
from firmware.epos2.client import BUSY, DONE, Epos2Config
from firmware.states import FAULT, IDLE, fault_name, state_name
from hil.can_tap import CanTap
from hil.fault_schedule import FaultSchedule, FaultWatch, FrameRouter
from hil.faults import make_fault
from hil.lockstep_bus import LockstepBus, LockstepCanPort, lockstep_pair
from hil.log_writer import make_log_writer
# PlantShaft, controller_config, make_brake_board, StartUpError: also imported from here by
# the wall-clock harness (hil.rig, hil.realtime, hil.realtime_brake) and the benchmarks
from hil.robot import (PlantShaft, SimulatedRobot, StartUpError, controller_config, drive_config,  # noqa: F401
                       make_brake_board, plant_summary)
from hil.scenario import Scenario
from hil.summary import hop_count, summarize
from host.controller_side import ControllerSide
from host.ports.can_port import CanBusPort
from host.ports.serial_port import RecordingBytePort
from host.recording import RunRecorder, close_all, new_run_folder, write_json_atomic
from sim_plant.brake_emulator import EmulatorBytePort

log = logging.getLogger(__name__)

Progress = Callable[[float, float, float, int], None]  # (t_s, total_s, x_m, hops)


class _Unwrapped:
    """Virtual elapsed microseconds (never wraps) beside the wrapping tick clock."""

    def __init__(self, clock: VirtualClock) -> None:
        self.clock = clock
        self.us = 0

    def advance(self, dt_us: int) -> None:
        self.us += dt_us
        self.clock.advance_us(dt_us)


def run_timing(duration_s: float, wall_s: float, wall0: float, **extra: Any) -> dict[str, Any]:
    """timing.json: the hopping phase's wall time ``wall_s`` and its real-time factor,
    the whole run's wall time since ``wall0`` (time.perf_counter), and ``extra``."""
    out = {"wall_s": round(wall_s, 3), "realtime_factor": round(duration_s / wall_s, 2) if wall_s > 0 else None,
           "total_wall_s": round(time.perf_counter() - wall0, 3)}
    out.update(extra)
    return out


class LockstepRig:
    """One lock-step run, wired: the simulated robot (``robot``), the controller on a
    virtual clock, the CAN bus pair and the brake link in between; ``run()`` executes
    the scenario, ``close()`` (or the ``with`` block) closes every file and bus.

    The faults read the rig through the names the rehearsal rig (hil.rig) offers too:
    ``drive_emu``, ``brake_emu``, ``shaft``, ``plant`` (the robot's parts), ``ctl_bus``,
    ``drive`` and ``brake`` (the controller's clients), ``cfg``, ``period_us``, ``time``
    (``.us``: virtual us since the start), ``t0_us`` (the hopping phase's start),
    ``rec``, ``sc``."""

    def __init__(self, sc: Scenario, folder: str, log_writer: str = "auto") -> None:
        sc.validate()
        self.sc = sc
        self.folder = folder
        # first: a failure while wiring is recorded too. The per-tick logs (ticks, plant,
        # CAN) are handed to the log writer every 100 ticks (virtual time: a killed
        # simulation loses at most its last 100 ms); with two CPUs a second process
        # formats and writes them, off this loop's core
        self.log_writer = make_log_writer(log_writer)
        try:
            self.rec = RunRecorder(folder, writer=self.log_writer)
        except BaseException:
            self.log_writer.close()
            raise
        self.tap: CanTap | None = None
        self._brake_log = None
        self._board = None  # the brake board, to close even if the robot never came together
        self.ctl_bus: can.BusABC | None = None
        self.emu_bus: can.BusABC | None = None
        try:
            self._wire(sc, folder)
        except BaseException as exc:
            self.rec.event(0.0, "aborted", error="%s: %s" % (type(exc).__name__, exc))
            self.close()
            raise

    # -- the fault view: the robot's parts -----------------------------------------------
    @property
    def drive_emu(self) -> Any:
        return self.robot.drive

    @property
    def brake_emu(self) -> Any:
        return self.robot.brake

    @property
    def shaft(self) -> PlantShaft:
        return self.robot.shaft

    @property
    def plant(self) -> Any:
        return self.robot.plant

    # -- wiring --------------------------------------------------------------------------
    def _wire(self, sc: Scenario, folder: str) -> None:
        self.cfg_kwargs = controller_config(sc)
        self.cfg = ControllerConfig(**self.cfg_kwargs)
        self.clock = VirtualClock(0)
        self.time = _Unwrapped(self.clock)
        self.period_us = self.cfg.tick_period_us
        self._board = make_brake_board(sc, self.clock.now)
        self.robot = SimulatedRobot(sc, self._board,
                                    drive_config(sc, self.cfg.gear_ratio, self.cfg.torque_constant_Nm_per_A))
        self._wire_can(sc, folder)
        self._wire_brake_link(folder)
        self._wire_run(sc)

    def _wire_can(self, sc: Scenario, folder: str) -> None:
        """The bus pair (the controller's end, the drive's end), its tap, the controller's
        CAN port on its end."""
        # two python-can buses joined in-process (python-can's "virtual" interface
        # works too, with threads-safe queues that cost ~3x more per frame)
        ctl: can.BusABC
        emu: can.BusABC
        if sc.can_interface == "virtual":
            chan = "robbit-hil-%d-%d" % (os.getpid(), id(self))
            ctl = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
            emu = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
        else:
            ctl, emu = lockstep_pair("robbit-hil")
        self.ctl_bus, self.emu_bus = ctl, emu
        # on the lock-step pair the frames move as (id, bytes), no python-can message
        self._recv: Callable[[], tuple[int, Any] | None] = (
            emu.recv_raw if isinstance(emu, LockstepBus) else self._recv_message)
        self._send: Callable[[int, bytes], None] = emu.send_raw if isinstance(emu, LockstepBus) else self._send_message
        self.tap = CanTap(os.path.join(folder, "can.log"), writer=self.log_writer)
        # one empty read ends a drain here (slcan needs two: its acknowledgement lines)
        # the controller produces a heartbeat that the drive consumes: a controller that
        # stops talking (bus-off, killed) makes the drive end the torque by itself
        self._can_port = LockstepCanPort(ctl) if isinstance(ctl, LockstepBus) else CanBusPort(ctl, reads_per_poll=1)
        self._drive_config = Epos2Config(
            gear=self.cfg.gear_ratio, kt_Nm_per_A=self.cfg.torque_constant_Nm_per_A,
            current_limit_mA=self.cfg.current_limit_mA, master_heartbeat_ms=10,
            master_heartbeat_timeout_ms=50)

    def _wire_brake_link(self, folder: str) -> None:
        """The brake board behind an in-process byte port, its traffic recorded."""
        self._brake_log = open(os.path.join(folder, "brake_link.log"), "w", buffering=1, encoding="utf-8")
        self.brake_port = RecordingBytePort(EmulatorBytePort(self._board), clock=self.clock,
                                            max_records=0, stream=self._brake_log)

    def _wire_run(self, sc: Scenario) -> None:
        """The controller's side on the rig's ports, the faults and the run's records."""
        # the lab-PC firmware on CPython; the board's firmware (runtimes board and
        # micropython) runs in hil.board_run, which wires the devices with this rig
        self.side = ControllerSide(self.clock, HopController(self.cfg), self._can_port, self._drive_config,
                                   self.brake_port, BrakeConfig())
        side = self.side
        self.meas, self.drive, self.brake, self.controller, self.loop = (side.meas, side.drive, side.brake,
                                                                         side.controller, side.loop)
        self.faults: list[dict[str, Any]] = []  # the controller's faults (host.fault_event rows)
        self._plant_every_us = max(1, int(round(1e6 / sc.plant_rate_hz)))
        self._next_plant_us = 0
        self.t0_us = 0
        self.samples_t: list[float] = []
        self.samples_x: list[float] = []
        self.faults_in = [make_fault(name, sc.seed) for name in sc.faults]
        self.router = FrameRouter(self.faults_in) if self.faults_in else None
        self.fault_report: list[dict[str, Any]] = []

    # -- one exchange with the devices ---------------------------------------------------
    def pump_devices(self) -> None:
        """The devices' side of the tick at t (``time.us``): the controller's frames to
        the drive (through the faults, if any), the brake board to t and its block to the
        plant, the drive's current loop to t + period and what it sent meanwhile back."""
        t_s = self.time.us * 1e-6
        robot = self.robot
        emu = robot.drive
        if self.router is not None:
            self._route_to_drive(t_s)
        else:
            tap_frame, notify, recv = self.tap.frame, emu.notify, self._recv
            fr = recv()
            while fr is not None:
                can_id, data = fr
                tap_frame(t_s, can_id, data, True)
                notify(can_id, data, t_s)  # it takes its own copy
                fr = recv()
        # the drive's answers (TPDOs at t_s) go out with what it sends while it runs
        # to the next tick (heartbeats), in order and stamped with their own times: the
        # controller reads nothing before the next tick either way
        brake = robot.brake
        brake.advance(self.clock.now)
        robot.set_block(brake.block_inserted)
        emu.advance(t_s + self.period_us * 1e-6)
        self._send_drive_frames()

    def _recv_message(self) -> tuple[int, bytes | bytearray] | None:
        """The next frame from the controller as (can_id, data), or None (a python-can
        bus other than the lock-step pair, e.g. ``virtual``)."""
        msg = self.emu_bus.recv(0)
        return None if msg is None else (msg.arbitration_id, msg.data)

    def _send_message(self, can_id: int, data: bytes) -> None:
        self.emu_bus.send(can.Message(arbitration_id=can_id, data=bytearray(data), is_extended_id=False))

    def _route_to_drive(self, t_s: float) -> None:
        router, tap, recv, now_us = self.router, self.tap, self._recv, self.time.us
        frames = router.release(True, now_us)
        fr = recv()
        while fr is not None:
            can_id, data = fr
            data = bytes(data)
            tap.frame(t_s, can_id, data, True)
            frames.extend(router.route(True, can_id, data, now_us))
            fr = recv()
        notify = self.robot.drive.notify
        for can_id, data in frames:
            notify(can_id, data, t_s)

    def _send_drive_frames(self) -> None:
        out = self.robot.drive.take_frames()
        router = self.router
        if router is not None:
            now_us = self.time.us
            routed = [(now_us * 1e-6, cid, dat) for cid, dat in router.release(False, now_us)]
            for t_s, can_id, data in out:
                routed.extend((t_s, cid, dat) for cid, dat in router.route(False, can_id, data, now_us))
            out = routed
        if not out:
            return
        tap_frame, send = self.tap.frame, self._send
        for t_s, can_id, data in out:
            tap_frame(t_s, can_id, data, False)
            # bytes of its own: the emulator's frames are; a fault's may be a bytearray
            send(can_id, data if type(data) is bytes else bytes(data))

    # -- start-up ------------------------------------------------------------------------
    def start_up(self, timeout_s: float = 15.0) -> None:
        """Commission the drive and wait for the brake's READY, in virtual time;
        StartUpError if either fails or ``timeout_s`` [s] passes."""
        self.meas.reset()  # a sample from before (e.g. a fault statusword) must not count
        self.drive.start_up(self.clock.now)
        self.brake.begin(self.clock.now)
        drive_done = False
        for _ in range(int(timeout_s * 1e6 / self.period_us)):
            now = self.clock.now
            if not drive_done:
                r = self.drive.start_up_step(now, self.meas)
                if r == DONE:
                    drive_done = True
                    self.meas.reset()  # only a TPDO sent after commissioning counts
                elif r != BUSY:
                    raise StartUpError("EPOS2 commissioning failed: %s" % self.drive.error_text())
            else:
                self.drive.read(now, self.meas)
                self.drive.write(now, 0)
            self.brake.poll(now, self.meas)
            if self.meas.brake_fault:
                raise StartUpError("brake link: %s" % self.brake.fault_name())
            if drive_done and self.brake.ready and self.meas.valid:
                self.rec.event(self.time.us * 1e-6, "devices_ready", drive=self.drive.error_text())
                return
            self.pump_devices()
            self.time.advance(self.period_us)
        raise StartUpError("devices not ready after %.1f s (drive done: %s, brake ready: %s)"
                           % (timeout_s, drive_done, self.brake.ready))

    def start_up_with_faults(self, start_up: Callable[[], None], refused: type[Exception]) -> None:
        """``start_up()`` with the scenario's start-up faults armed. A refusal
        (``refused``) goes into the fault report; the operator retries once where each
        of those faults is transient. Raised: a refusal without a start-up fault, or
        one that a retry cannot clear."""
        startup = [f for f in self.faults_in if f.expect == "startup"]
        for f in startup:
            f.arm(self)
        try:
            start_up()
        except refused as e:
            if not startup:
                raise
            self.fault_report.append({"fault": startup[0].name, "startup_error": str(e),
                                      "torque_applied": self.drive_emu.state == cia402.OPERATION_ENABLED})
            self.rec.event(0.0, "startup_failed", error=str(e))
            if not all(f.transient for f in startup):
                raise
            log.info("start-up refused (%s); the operator retries", e)
            start_up()  # the refusal was transient
            self.fault_report[-1]["recovered"] = True

    def find_pins(self, timeout_s: float = 5.0) -> dict[str, Any]:
        """The speed hold's pin probe (``HopController.find_pins``) before the run, as
        the lab's pre-flight does: returns what it did, for the summary."""
        t_start = self.time.us
        if not self.controller.find_pins():
            return {"ran": False}
        self.loop.begin()
        n = 0
        while self.controller.state != IDLE and n < int(timeout_s * 1e6 / self.period_us):
            self.loop.tick()
            if self.controller.state == FAULT:
                break
            self.pump_devices()
            self.time.advance(self.period_us)
            n += 1
        hold = getattr(self.controller, "hold", None)  # not visible through the MicroPython relay
        res = {"ran": True, "pins_known": bool(hold.pin_known) if hold is not None else None,
               "elapsed_ms": round((self.time.us - t_start) * 1e-3, 1), "state": state_name(self.controller.state),
               "driven_against_block_max_ms": round(self.shaft.driven_max_s * 1e3, 3)}
        self.rec.event(0.0, "pin_probe", **res)
        self.shaft.reset_driven()  # the run's own figures start here
        return res

    def _probe_pins(self) -> dict[str, Any] | None:
        """The pin probe where the scenario and the speed hold ask for it (else None)."""
        if not (self.sc.find_pins and self.cfg.speed_hold):
            return None
        probe = self.find_pins()
        if self.controller.state == FAULT:
            raise StartUpError("pin probe ended in FAULT: %s" % fault_name(self.controller.fault_code))
        return probe

    def begin_hopping(self) -> None:
        """The hopping phase starts now: ``t0_us``; engagements so far are no hops."""
        self.t0_us = self.time.us
        self.robot.skip_engagements()

    def _start_controller(self) -> None:
        self.loop.begin()
        self.controller.start()

    def recover(self) -> None:
        """The operator's explicit reset after a transient fault: re-commission the drive,
        clear the brake link, reset and restart the controller."""
        self.rec.event((self.time.us - self.t0_us) * 1e-6, "reset")
        self.controller.reset()
        self.brake.clear_fault(self.clock.now)
        self.start_up()
        self.loop.begin()
        self.controller.start()

    # -- the run -------------------------------------------------------------------------
    def safe_now(self) -> bool:
        """The robot's safe state as the devices see it (``SimulatedRobot.safe_now``)."""
        return self.robot.safe_now()

    def fault_watch(self) -> FaultWatch:
        """The schedule of the scenario's running faults, and the watch over them."""
        running = [f for f in self.faults_in if f.expect != "startup"]
        return FaultWatch(FaultSchedule(running, int(round(self.sc.fault_at_s * 1e6))), self.sc.recover)

    def record_plant(self, t_rel_us: int) -> None:
        """At ``t_rel_us`` [us from t0]: plant.csv's row when one is due (plant_rate_hz),
        and a hops.csv row for each brake engagement since the last call."""
        robot = self.robot
        if t_rel_us >= self._next_plant_us:
            self._next_plant_us += self._plant_every_us
            t = t_rel_us * 1e-6
            self.rec.plant.append(robot.plant_row(t))
            self.samples_t.append(t)
            self.samples_x.append(robot.plant.x)
        for n, e in robot.new_engagements():
            self.rec.hops.append((n, e.t_s - self.t0_us * 1e-6, e.ideal_impulse_Nms, self.sc.impulse_limit_Nms,
                                  e.rel_speed_before_rad_s))

    def flush_logs(self) -> None:
        """Hand the per-tick logs kept so far to the writer, and flush hops.csv: a run
        killed after this loses only what came later."""
        self.log_writer.flush()
        self.rec.hops.flush()

    def run(self, progress: Progress | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
        """Start-up (its faults armed), the pin probe where asked, the hopping phase;
        returns (summary, timing)."""
        wall0 = time.perf_counter()
        self.start_up_with_faults(self.start_up, StartUpError)
        probe = self._probe_pins()
        self.begin_hopping()
        self._start_controller()
        self.rec.event(0.0, "start", state=state_name(self.controller.state), t0_s=self.t0_us * 1e-6)
        watch = self.fault_watch()
        wall = self._hop(watch, progress)
        self.loop.safe()
        watch.report(self, self.controller.hops, self.controller.state)
        shaft = self.shaft
        summary = self.summary(self.sc.runtime, self.controller.hops, speed_hold=int(self.cfg.speed_hold),
                               servo_us_per_deg=self.sc.servo_us_per_deg,
                               # torque at the flywheel while a pin rests on the block: longest stretch, count
                               driven_against_block_max_ms=round(shaft.driven_max_s * 1e3, 3),
                               driven_against_block_stretches=shaft.driven_stretches)
        if probe is not None:
            summary["pin_probe"] = probe
        return summary, run_timing(self.sc.duration_s, wall, wall0)

    def _hop(self, watch: FaultWatch, progress: Progress | None) -> float:
        """The hopping phase: duration / period + 1 control ticks from t0, each but the
        last followed by the devices' exchange; returns its wall time [s]."""
        sc, period_us, t0_us, vt = self.sc, self.period_us, self.t0_us, self.time
        n_ticks = int(round(sc.duration_s * 1e6 / period_us))
        schedule, controller = watch.schedule, self.controller
        loop_tick, rec_tick, pump, advance_time = self.loop.tick, self.rec.tick, self.pump_devices, vt.advance
        record_plant = self.record_plant
        last_state = None
        wall0 = time.perf_counter()
        for k in range(n_ticks + 1):
            t_rel_us = vt.us - t0_us
            schedule.step(self, t_rel_us)
            out = loop_tick()
            rec_tick(t_rel_us * 1e-6, out)
            if out.state != last_state:
                last_state = out.state
                if last_state == FAULT:
                    watch.fault(self, t_rel_us, self.side.fault_row(t_rel_us * 1e-6, out.fault))
            record_plant(t_rel_us)
            if k == n_ticks:
                break
            pump()
            advance_time(period_us)
            if schedule.injected_us is not None and watch.reset_due(self, vt.us - t0_us):
                hops = controller.hops
                self.recover()
                watch.reset_done(hops, vt.us - t0_us)
            if k % 100 == 0:
                self.flush_logs()
            if progress is not None and k % 1000 == 0:
                progress(t_rel_us * 1e-6, sc.duration_s, self.robot.plant.x, controller.hops)
        return time.perf_counter() - wall0

    def summary(self, runtime: str, brake_commands: int, **extra: Any) -> dict[str, Any]:
        """summary.json of the run so far: the hops from t0 (hil.summary), the
        scenario's figures, ``runtime``, the ``brake_commands`` sent, ``extra``."""
        sc, t0_s = self.sc, self.t0_us * 1e-6
        details = self.robot.engagements_since(t0_s)
        eng = [(e.t_s - t0_s, e.ideal_impulse_Nms, e.rel_speed_before_rad_s) for e in details]
        hops = hop_count(details, self.plant.flew_since_engagement)
        fields = {"motor_torque_Nm": sc.motor_torque_Nm, "flywheel_torque_Nm": self.cfg.flywheel_torque_Nm,
                  "shape": sc.shape, "runtime": runtime, "clock": sc.clock, "brake_board": sc.brake_board,
                  "seed": sc.seed, "brake_commands": brake_commands,
                  "brake_latency_compensation_ms": sc.brake_latency_ms, "can_frames": self.tap.frames}
        fields.update(extra)
        fields.update(plant_summary(sc))
        out = summarize(self.samples_t, self.samples_x, eng, sc.impulse_limit_Nms, self.faults, hops=hops,
                        extra=fields)
        if self.fault_report:
            out["fault_injection"] = self.fault_report
        return out

    def close(self) -> None:
        """Close every file and bus that was opened (also after a failed wiring), each
        even if another fails; the log writer last, once it has everything."""
        close_all([self.rec.close]
                  + [f.close for f in (self.tap, self._brake_log, self._board) if f is not None]
                  + [bus.shutdown for bus in (self.ctl_bus, self.emu_bus) if bus is not None]
                  + [self.log_writer.close])

    def __enter__(self) -> LockstepRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _progress_line(t_s: float, total_s: float, x_m: float, hops: int) -> None:
    # a terminal gets one line updated in place; a pipe or a log file plain lines
    tty = sys.stderr.isatty()
    sys.stderr.write("%s  t = %5.2f / %.2f s   x = %+.3f m   hops = %d%s" % (
        "\r" if tty else "", t_s, total_s, x_m, hops, " " if tty else "\n"))
    sys.stderr.flush()


def run_lockstep(sc: Scenario, out_root: str = "runs", folder: str | None = None, progress: bool = True,
                 plots: bool = True, log_writer: str = "auto") -> tuple[str, dict[str, Any]]:
    """Run ``sc`` in lock-step; returns (folder, summary). Everything recorded so far
    stays readable in ``folder`` if the run fails; the failure is re-raised.
    ``log_writer``: "process" (the logs are formatted in a second process), "inline",
    or "auto" (a second process where two CPUs are usable)."""
    sc = sc.validate() if isinstance(sc, Scenario) else sc
    if sc.runtime != "cpython":
        raise ValueError("runtime %s is the board's firmware: run it with hil.board_run.run_board_lockstep"
                         % sc.runtime)
    if folder is None:
        folder = new_run_folder(out_root, sc.label())
    else:
        os.makedirs(folder, exist_ok=True)
    rig = LockstepRig(sc, folder, log_writer=log_writer)
    return record_run(rig, rig.run, folder, None, progress, plots)


def record_run(rig: LockstepRig, run: Callable[..., tuple[dict, dict]], folder: str, session: Any = None,
               progress: bool = True, plots: bool = True) -> tuple[str, dict[str, Any]]:
    """``run(progress=...)`` to its end, then summary.json and timing.json; a failure
    leaves an ``aborted`` event and is re-raised; the rig (and the MicroPython session)
    is closed on every way out. Returns (folder, summary)."""
    try:
        summary, timing = run(progress=_progress_line if progress else None)
        if progress and sys.stderr.isatty():
            sys.stderr.write("\n")
        write_json_atomic(os.path.join(folder, "summary.json"), summary)
        write_json_atomic(os.path.join(folder, "timing.json"), timing)
    except BaseException as exc:
        rig.rec.event((rig.time.us - rig.t0_us) * 1e-6, "aborted", error="%s: %s" % (type(exc).__name__, exc))
        raise
    finally:
        rig.close()
        if session is not None:
            session.close()
    if plots:
        from hil.plots import plot_run

        plot_run(folder)
    return folder, summary
