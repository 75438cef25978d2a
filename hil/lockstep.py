"""Lock-step HIL: the unchanged controller hops the simulated Robbit through the
emulated EPOS2 (CANopen over a python-can virtual bus) and the emulated Arduino brake
(our serial protocol over an in-process byte port), in virtual time.

Per control tick at virtual time t:
  1. the control loop ticks: read (the TPDO sampled at t - period) -> update -> write
     (RPDO1 current setpoint, SYNC; brake command bytes);
  2. the drive emulator takes the frames at t and answers the SYNC with a TPDO sampled
     at t; the brake emulator runs to t, its servo moves the block in the plant;
  3. the drive emulator runs its current loop to t + period, stepping the plant's
     shaft (the physics runs in its own substeps of plant_dt_s inside).
Nothing runs on a thread and nothing reads the wall clock except the progress line, so
the same scenario and seed give the same recording byte for byte.

Long module: the rig's wiring, start-up, fault-injection hooks and tick loop share the
rig's state, and the tick loop is one compiled module (sim_plant.accel) with no
cross-module calls in the hot path.
"""

import os
import random
import sys
import time

import can

from firmware.brake.client import BrakeClient, BrakeConfig
from firmware.clock import VirtualClock
from firmware.config import ControllerConfig
from firmware.controller import HopController
from firmware.epos2 import cia402
from firmware.epos2.client import BUSY, DONE, Epos2Client, Epos2Config
from firmware.loop import ControlLoop
from firmware.measurement import Measurement
from firmware.states import FAULT, IDLE, fault_name, state_name
from hil.can_tap import CanTap
from hil.fault_schedule import FaultSchedule
from hil.faults import make_fault
from hil.lockstep_bus import lockstep_pair
from hil.log_writer import make_log_writer
from host.fault_event import fault_event
from host.recording import RunRecorder, close_all, new_run_folder, write_json_atomic
from hil.scenario import Scenario, make_shape
from hil.summary import hop_count, summarize
from host.ports.can_port import CanBusPort
from host.ports.serial_port import RecordingBytePort
from sim_plant.brake_emulator import BrakeEmulator, EmulatorBytePort, ServoParams
from sim_plant.epos2_emulator import EmulatorConfig, Epos2Emulator
from sim_plant.physics import Plant, RobotParams


ENCODER_LINES = 1024  # the emulated drive's encoder (the controller is told its counts)


class StartUpError(RuntimeError):
    """The devices could not be brought up (commissioning failed, brake never ready)."""


def make_brake_board(sc, start_us, avr_class=None):
    """The brake board of ``sc``: the Python twin, or the sketch's real image in simavr,
    built (once per servo travel) with the scenario's geometry. ``avr_class``: the
    AvrBoard (sub)class to run it in (the real-time harness paces one to the wall clock)."""
    servo = ServoParams(engage_travel_deg=sc.servo_travel_deg, us_per_deg=sc.servo_us_per_deg)
    if sc.brake_board == "python":
        return BrakeEmulator(servo=servo, boot_delay_us=sc.brake_boot_ms * 1000, start_us=start_us)
    from host import brake_build
    from sim_plant.avr_board import AvrBoard, AvrBoardError, missing_runner

    why = brake_build.missing_toolchain() or missing_runner()
    if why:
        raise StartUpError("--brake-board avr: %s" % why)
    try:
        # the servo speed too, where it is not the sketch's default (bench_impulse varies it)
        speed = "" if servo.us_per_deg == 3167 else "_us%d" % servo.us_per_deg
        image = brake_build.build(out_dir=brake_build.BUILD_DIR.parent / ("arduino_brake_travel%d%s"
                                                                          % (servo.engage_travel_deg, speed)),
                                  defines=("BRAKE_ENGAGE_TRAVEL_DEG=%d" % servo.engage_travel_deg,
                                           "BRAKE_US_PER_DEG=%d" % servo.us_per_deg))
        return (avr_class or AvrBoard)(image=image.elf, servo=servo, boot_delay_us=sc.brake_boot_ms * 1000,
                                       start_us=start_us)
    except (brake_build.BrakeBuildError, AvrBoardError) as e:
        raise StartUpError("--brake-board avr: %s" % e) from None


class PlantShaft:
    """The drive emulator's view of the flywheel: it samples the relative angle and
    speed and steps the plant with the torque its current loop produces. Encoder faults
    are injected here: a frozen reading or an offset."""

    # a flywheel torque above this while a pin rests on the block is "driven against it"
    DRIVEN_NM = 0.005

    def __init__(self, plant):
        self.plant = plant
        self.motor_torque_Nm = 0.0
        self.flywheel_torque_Nm = 0.0
        self.frozen_angle_rad = None
        self.angle_offset_rad = 0.0
        self.driven_s = 0.0  # the current stretch of torque against the engaged block
        self.driven_max_s = 0.0
        self.driven_stretches = 0

    @property
    def rel_angle_rad(self):
        if self.frozen_angle_rad is not None:
            return self.frozen_angle_rad
        return self.plant.rel_angle_rad + self.angle_offset_rad

    @property
    def rel_speed_rad_s(self):
        return self.plant.rel_speed_rad_s

    def freeze_encoder(self):
        """Fault injection: the encoder reads the present angle from now on."""
        self.frozen_angle_rad = self.plant.rel_angle_rad

    def release_encoder(self):
        """The encoder follows the shaft again (after ``freeze_encoder``)."""
        self.frozen_angle_rad = None

    def shift_encoder(self, offset_rad):
        """Fault injection: the encoder's reading jumps by ``offset_rad`` [rad, at the flywheel]."""
        self.angle_offset_rad += offset_rad

    def advance(self, dt_s):
        plant = self.plant
        locked = plant.brake_locked
        plant.advance(dt_s, self.flywheel_torque_Nm)
        if (locked or plant.brake_locked) and abs(self.flywheel_torque_Nm) > self.DRIVEN_NM:
            if self.driven_s == 0.0:
                self.driven_stretches += 1
            self.driven_s += dt_s
            if self.driven_s > self.driven_max_s:
                self.driven_max_s = self.driven_s
        else:
            self.driven_s = 0.0


class _Unwrapped:
    """Virtual elapsed microseconds (never wraps) beside the wrapping tick clock."""

    def __init__(self, clock):
        self.clock = clock
        self.us = 0

    def advance(self, dt_us):
        self.us += dt_us
        self.clock.advance_us(dt_us)


def controller_config(sc):
    kw = dict(motor_torque_Nm=sc.motor_torque_Nm, impulse_limit_Nms=sc.impulse_limit_Nms, brake_latency_ms=sc.brake_latency_ms,
              encoder_counts_per_rev=4 * ENCODER_LINES)
    kw.update(sc.controller)
    return kw


class LockstepRig:
    """Everything of one lock-step run, wired; ``run()`` executes the scenario."""

    def __init__(self, sc, folder, session=None, log_writer="auto"):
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
        self.tap = None
        self._brake_log = None
        self.ctl_bus = self.emu_bus = None
        try:
            self._wire(sc, folder, session)
        except BaseException as exc:
            self.rec.event(0.0, "aborted", error="%s: %s" % (type(exc).__name__, exc))
            self.close()
            raise

    def _wire(self, sc, folder, session):
        self.cfg_kwargs = controller_config(sc)
        self.cfg = ControllerConfig(**self.cfg_kwargs)
        rng = random.Random(sc.seed)
        self.clock = VirtualClock(0)
        self.time = _Unwrapped(self.clock)
        self.period_us = self.cfg.tick_period_us

        params = RobotParams()
        self.plant = Plant(params=params, shape=make_shape(sc.shape), dt_s=sc.plant_dt_s)
        st = self.plant.state_dict()
        st["phi_R"] = st["phi"] + rng.uniform(0.0, 6.283185307179586)  # where the pins start
        self.plant.set_state(st)
        self.shaft = PlantShaft(self.plant)

        # CAN: two python-can buses joined in-process (python-can's "virtual" interface
        # works too, with threads-safe queues that cost ~3x more per frame)
        if sc.can_interface == "virtual":
            chan = "robbit-hil-%d-%d" % (os.getpid(), id(self))
            self.ctl_bus = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
            self.emu_bus = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
        else:
            self.ctl_bus, self.emu_bus = lockstep_pair("robbit-hil")
        self.tap = CanTap(os.path.join(folder, "can.log"), writer=self.log_writer)
        self.drive_emu = Epos2Emulator(
            shaft=self.shaft,
            config=EmulatorConfig(gear=self.cfg.gear_ratio, kt_Nm_per_A=self.cfg.torque_constant_Nm_per_A,
                                  substep_s=sc.drive_substep_s, encoder_lines=ENCODER_LINES),
            start_s=0.0,
        )
        # one empty read ends a drain here (slcan needs two: its acknowledgement lines)
        # the controller produces a heartbeat that the drive consumes: a controller that
        # stops talking (bus-off, killed) makes the drive end the torque by itself
        self.drive = Epos2Client(CanBusPort(self.ctl_bus, reads_per_poll=1), Epos2Config(
            gear=self.cfg.gear_ratio, kt_Nm_per_A=self.cfg.torque_constant_Nm_per_A,
            current_limit_mA=self.cfg.current_limit_mA, master_heartbeat_ms=10,
            master_heartbeat_timeout_ms=50))

        # brake: the Arduino emulator behind an in-process byte port, traffic recorded
        self.brake_emu = make_brake_board(sc, self.clock.now)
        self._brake_log = open(os.path.join(folder, "brake_link.log"), "w", buffering=1, encoding="utf-8")
        self.brake_port = RecordingBytePort(EmulatorBytePort(self.brake_emu), clock=self.clock,
                                            max_records=0, stream=self._brake_log)
        self.brake = BrakeClient(self.brake_port, BrakeConfig())

        self.meas = Measurement()
        # the lab-PC firmware on CPython; the board's firmware (runtimes board and
        # micropython) runs in hil.board_run, which wires the devices with this rig
        self.controller = HopController(self.cfg)
        self.loop = None
        self.faults = []
        self._plant_every_us = max(1, int(round(1e6 / sc.plant_rate_hz)))
        self._next_plant_us = 0
        self._eng_seen = 0
        self.t0_us = 0
        self.samples_t, self.samples_x = [], []
        self.faults_in = [make_fault(name, sc.seed) for name in sc.faults]
        self._block = None  # the brake block state last given to the plant
        self._delayed = []  # (release_us, to_drive, can_id, data)
        self.fault_report = []

    # -- the bus between the controller's adapter and the drive, with injected faults
    def _route(self, to_drive, can_id, data):
        out = [(0.0, can_id, data)]
        for f in self.faults_in:
            if f.active:
                nxt = []
                for d, cid, dat in out:
                    for d2, cid2, dat2 in (f.to_drive(self.time.us * 1e-6, cid, dat) if to_drive
                                           else f.to_controller(self.time.us * 1e-6, cid, dat)):
                        nxt.append((d + d2, cid2, dat2))
                out = nxt
        now = self.time.us
        ready = []
        for d, cid, dat in out:
            if d <= 0.0:
                ready.append((cid, dat))
            else:
                self._delayed.append((now + int(round(d * 1e6)), to_drive, cid, dat))
        return ready

    def _release_delayed(self, to_drive):
        if not self._delayed:
            return []
        now = self.time.us
        due = [x for x in self._delayed if x[0] <= now and x[1] == to_drive]
        if due:
            self._delayed = [x for x in self._delayed if not (x[0] <= now and x[1] == to_drive)]
        return [(cid, dat) for _, _, cid, dat in due]

    # -- one exchange with the devices ---------------------------------------------
    def _pump_devices(self):
        t_s = self.time.us * 1e-6
        emu, tap, recv = self.drive_emu, self.tap, self.emu_bus.recv
        if self.faults_in:
            frames = self._release_delayed(True)
            msg = recv(0)
            while msg is not None:
                data = bytes(msg.data)
                tap.frame(t_s, msg.arbitration_id, data, True)
                frames.extend(self._route(True, msg.arbitration_id, data))
                msg = recv(0)
            for can_id, data in frames:
                emu.notify(can_id, data, t_s)
        else:
            tap_frame, notify = tap.frame, emu.notify
            msg = recv(0)
            while msg is not None:
                can_id, data = msg.arbitration_id, msg.data
                tap_frame(t_s, can_id, data, True)
                notify(can_id, data, t_s)  # it takes its own copy
                msg = recv(0)
        # the drive's answers (TPDOs at t_s) go out with what it sends while it runs
        # to the next tick (heartbeats), in order and stamped with their own times: the
        # controller reads nothing before the next tick either way
        brake_emu = self.brake_emu
        brake_emu.advance(self.clock.now)
        block = brake_emu.block_inserted
        if block != self._block:  # the plant only needs the changes
            self._block = block
            self.plant.set_block(block)
        emu.advance(t_s + self.period_us * 1e-6)
        self._send_drive_frames()

    def _send_drive_frames(self):
        out = self.drive_emu.take_frames()
        if not out and not self._delayed:
            return
        if self.faults_in:
            routed = [(self.time.us * 1e-6, cid, dat) for cid, dat in self._release_delayed(False)]
            for t_s, can_id, data in out:
                routed.extend((t_s, cid, dat) for cid, dat in self._route(False, can_id, data))
            out = routed
        tap_frame, send, message = self.tap.frame, self.emu_bus.send, can.Message
        for t_s, can_id, data in out:
            tap_frame(t_s, can_id, data, False)
            send(message(arbitration_id=can_id, data=bytearray(data), is_extended_id=False))

    # -- phases ---------------------------------------------------------------------
    def start_up(self, timeout_s=15.0):
        """Commission the drive and wait for the brake's READY, in virtual time."""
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
            self._pump_devices()
            self.time.advance(self.period_us)
        raise StartUpError("devices not ready after %.1f s (drive done: %s, brake ready: %s)"
                           % (timeout_s, drive_done, self.brake.ready))

    def _record_plant(self, t_rel_us):
        p = self.plant
        if t_rel_us >= self._next_plant_us:
            self._next_plant_us += self._plant_every_us
            t = t_rel_us * 1e-6
            self.rec.plant.append((t, p.x, p.y, p.phi, p.dx, p.rel_speed_rad_s, self.shaft.flywheel_torque_Nm,
                                   p.normal_force_N, p.tangential_force_N, p.phase, int(self.brake_emu.block_inserted)))
            self.samples_t.append(t)
            self.samples_x.append(p.x)
        details = p.engagement_details
        while self._eng_seen < len(details):
            e = details[self._eng_seen]
            self._eng_seen += 1
            self.rec.hops.append((self._eng_seen, e.t_s - self.t0_us * 1e-6, e.ideal_impulse_Nms,
                                  self.sc.impulse_limit_Nms, e.rel_speed_before_rad_s))

    def safe_now(self):
        """The robot's safe state as the devices see it: drive torque zero and not
        enabled (or unpowered); brake released, unless its link is gone."""
        emu = self.drive_emu
        drive_safe = emu.silent or (emu.state != cia402.OPERATION_ENABLED and abs(emu.current_mA) < 1.0)
        b = self.brake_emu
        brake_safe = b.vanished or b.release_commanded
        return drive_safe and brake_safe

    def _start_controller(self):
        self._eng_seen = len(self.plant.engagement_details)
        if self.loop is None:
            self.loop = ControlLoop(self.clock, self.controller, self.drive, self.brake, self.meas)
        self.loop.begin()
        self.controller.start()

    def find_pins(self, timeout_s=5.0):
        """The speed hold's pin probe (``HopController.find_pins``) before the run, as
        the lab's pre-flight does: returns what it did, for the summary."""
        self.loop = ControlLoop(self.clock, self.controller, self.drive, self.brake, self.meas)
        t_start = self.time.us
        if not self.controller.find_pins():
            return {"ran": False}
        self.loop.begin()
        n = 0
        while self.controller.state != IDLE and n < int(timeout_s * 1e6 / self.period_us):
            self.loop.tick()
            if self.controller.state == FAULT:
                break
            self._pump_devices()
            self.time.advance(self.period_us)
            n += 1
        hold = getattr(self.controller, "hold", None)  # not visible through the MicroPython relay
        res = {"ran": True, "pins_known": bool(hold.pin_known) if hold is not None else None,
               "elapsed_ms": round((self.time.us - t_start) * 1e-3, 1), "state": state_name(self.controller.state),
               "driven_against_block_max_ms": round(self.shaft.driven_max_s * 1e3, 3)}
        self.rec.event(0.0, "pin_probe", **res)
        # the run's own figures start here
        self.shaft.driven_s = self.shaft.driven_max_s = 0.0
        self.shaft.driven_stretches = 0
        return res

    def recover(self):
        """The operator's explicit reset after a transient fault: re-commission the drive,
        clear the brake link, reset and restart the controller."""
        self.rec.event((self.time.us - self.t0_us) * 1e-6, "reset")
        self.controller.reset()
        self.brake.clear_fault(self.clock.now)
        self.start_up()
        self.loop.begin()
        self.controller.start()
        self.recovered_at_us = self.time.us - self.t0_us

    def _start_up_with_faults(self):
        startup = [f for f in self.faults_in if f.expect == "startup"]
        for f in startup:
            f.arm(self)
        try:
            self.start_up()
        except StartUpError as e:
            if not startup:
                raise
            self.fault_report.append({"fault": startup[0].name, "startup_error": str(e),
                                      "torque_applied": self.drive_emu.state == cia402.OPERATION_ENABLED})
            self.rec.event(0.0, "startup_failed", error=str(e))
            if not all(f.transient for f in startup):
                raise
            self.start_up()  # the operator retries: the refusal was transient
            self.fault_report[-1]["recovered"] = True

    def run(self, progress=None):
        sc = self.sc
        wall0 = time.perf_counter()
        self._start_up_with_faults()
        probe = None
        if sc.find_pins and self.cfg.speed_hold:
            probe = self.find_pins()
            if self.controller.state == FAULT:
                raise StartUpError("pin probe ended in FAULT: %s" % fault_name(self.controller.fault_code))
        self.t0_us = self.time.us
        self._start_controller()
        self.rec.event(0.0, "start", state=state_name(self.controller.state), t0_s=self.t0_us * 1e-6)
        n_ticks = int(round(sc.duration_s * 1e6 / self.period_us))
        at_us = int(round(sc.fault_at_s * 1e6))
        running = [f for f in self.faults_in if f.expect != "startup"]
        schedule = FaultSchedule(running, at_us)
        injected_us = None
        stopped = False
        safe_us = None
        first_fault = None
        self.recovered_at_us = None
        hops_at_recovery = None
        last_state = None
        loop_tick, rec_tick, pump, advance_time = self.loop.tick, self.rec.tick, self._pump_devices, self.time.advance
        period_us = self.period_us
        wall_hop0 = time.perf_counter()
        for k in range(n_ticks + 1):
            t_rel_us = self.time.us - self.t0_us
            schedule.step(self, t_rel_us)
            injected_us, stopped = schedule.injected_us, schedule.stopped
            out = loop_tick()
            rec_tick(t_rel_us * 1e-6, out)
            if out.state != last_state:
                if out.state == FAULT:
                    fault = fault_event(t_rel_us * 1e-6, out.fault, self.controller.fault_detail,
                                        self.brake.fault_name(), drive=self.drive.error_text())
                    self.faults.append(fault)
                    self.rec.event(t_rel_us * 1e-6, "fault", **fault)
                    if first_fault is None and injected_us is not None:
                        first_fault = (t_rel_us, fault["fault"])
                last_state = out.state
            self._record_plant(t_rel_us)
            if k == n_ticks:
                break
            pump()
            advance_time(period_us)
            if injected_us is not None and safe_us is None and first_fault is not None and self.safe_now():
                safe_us = self.time.us - self.t0_us
            if (sc.recover and stopped and first_fault is not None and self.recovered_at_us is None
                    and safe_us is not None and self.time.us - self.t0_us >= injected_us + max(
                        f.duration_s for f in running) * 1e6 + 0.2e6):
                hops_at_recovery = self.controller.hops
                self.recover()
            if k % 100 == 0:
                self.log_writer.flush()  # ticks, plant and CAN: a killed run keeps all but its last 100 ms
                self.rec.hops.flush()
            if progress is not None and k % 1000 == 0:
                progress(t_rel_us * 1e-6, sc.duration_s, self.plant.x, self.controller.hops)
        wall = time.perf_counter() - wall_hop0
        self.loop.safe()
        schedule.report(self, first_fault, safe_us, self.recovered_at_us is not None and hops_at_recovery is not None
                        and self.controller.hops > hops_at_recovery and self.controller.state != FAULT)
        eng = [(e.t_s - self.t0_us * 1e-6, e.ideal_impulse_Nms, e.rel_speed_before_rad_s)
               for e in self.plant.engagement_details if e.t_s >= self.t0_us * 1e-6]
        hops = hop_count([e for e in self.plant.engagement_details if e.t_s >= self.t0_us * 1e-6],
                         self.plant.flew_since_engagement)
        summary = summarize(self.samples_t, self.samples_x, eng, sc.impulse_limit_Nms, self.faults, hops=hops, extra={
            "motor_torque_Nm": sc.motor_torque_Nm, "flywheel_torque_Nm": self.cfg.flywheel_torque_Nm,
            "shape": sc.shape, "runtime": sc.runtime, "clock": sc.clock, "brake_board": sc.brake_board,
            "seed": sc.seed, "brake_commands": self.controller.hops,
            "brake_latency_compensation_ms": sc.brake_latency_ms,
            "can_frames": self.tap.frames,
            "speed_hold": int(self.cfg.speed_hold),
            "servo_us_per_deg": sc.servo_us_per_deg,
            # torque at the flywheel while a pin rests on the block: longest stretch, count
            "driven_against_block_max_ms": round(self.shaft.driven_max_s * 1e3, 3),
            "driven_against_block_stretches": self.shaft.driven_stretches,
        })
        if self.fault_report:
            summary["fault_injection"] = self.fault_report
        if probe is not None:
            summary["pin_probe"] = probe
        timing = {"wall_s": round(wall, 3), "realtime_factor": round(sc.duration_s / wall, 2) if wall > 0 else None,
                  "total_wall_s": round(time.perf_counter() - wall0, 3)}
        return summary, timing

    def close(self):
        """Close every file and bus that was opened (also after a failed wiring), each
        even if another fails; the log writer last, once it has everything."""
        close_all([self.rec.close]
                  + [f.close for f in (self.tap, self._brake_log, getattr(self, "brake_emu", None)) if f is not None]
                  + [bus.shutdown for bus in (self.ctl_bus, self.emu_bus) if bus is not None]
                  + [self.log_writer.close])


def _progress_line(t_s, total_s, x_m, hops):
    # a terminal gets one line updated in place; a pipe or a log file plain lines
    tty = sys.stderr.isatty()
    sys.stderr.write("%s  t = %5.2f / %.2f s   x = %+.3f m   hops = %d%s" % (
        "\r" if tty else "", t_s, total_s, x_m, hops, " " if tty else "\n"))
    sys.stderr.flush()


def run_lockstep(sc, out_root="runs", folder=None, progress=True, plots=True, log_writer="auto"):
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
    session = None
    rig = LockstepRig(sc, folder, session=session, log_writer=log_writer)
    return record_run(rig, rig.run, folder, session, progress, plots)


def record_run(rig, run, folder, session=None, progress=True, plots=True):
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
