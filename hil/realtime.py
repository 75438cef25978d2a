"""Real-time HIL: the plant paced by the wall clock, the controller in its own process
on python-can's ``slcan`` interface and a pty brake port -- exactly as ``robbit run``
drives the USB adapters in the lab.

This process serves an emulated LAWICEL adapter (``SlcanAdapter``) in front of the
emulated EPOS2 and the emulated Arduino (``PtyBrakeEmulator``) on pseudo-terminals,
writes a lab configuration naming their paths and starts ``robbit run`` on it. The
plant loop here steps the drive emulator (and with it the physics) to the wall clock.
"""

import json
import os
import random
import signal
import subprocess
import sys
import time

from atomic_io import atomic_write
from firmware.epos2 import cia402
from hil.lockstep import PlantShaft, controller_config
from host.recording import RunRecorder, new_run_folder, write_json_atomic
from hil.scenario import make_shape
from hil.summary import hop_count, summarize
from host.lab import HARNESS_PID_ENV
from host.realtime import children_without_realtime, drop_realtime, request_realtime
from sim_plant.slcan_adapter import SlcanAdapter
from hil.realtime_brake import brake_board_failure, brake_timing, realtime_brake_board
from sim_plant.epos2_emulator import EmulatorConfig, Epos2Emulator
from sim_plant.physics import Plant, RobotParams


# SCHED_FIFO priority of the plant loop and of the controller (host/lab_config.py's
# default): both below the kernel's interrupt threads
DEFAULT_RT_PRIORITY = 40
# staleness bound of the real-time HIL's controller (the lab default is 10 ms; a
# scenario's own controller setting wins): as the 20 ms overrun bound below
EMULATED_DRIVE_STALE_US = 20000
# the harness serving the emulated drive stalled for up to 155 ms under load while the
# controller commissioned (issue 16): the canopen library's SDO timeout, not the lab's 100 ms
EMULATED_DRIVE_SDO_TIMEOUT_MS = 300


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    return repr(v)


def write_lab_toml(path, sections):
    with atomic_write(path, "w") as f:
        for name, fields in sections.items():
            f.write("[%s]\n" % name)
            for k, v in fields.items():
                f.write("%s = %s\n" % (k, _toml_value(v)))
            f.write("\n")


def brake_delays(ticks_csv, t0_abs_s, engagements_abs_s):
    """Delay from each brake command (rising edge of the tick records' brake column, at
    absolute monotonic time t0_abs_s + t_s) to the next plant engagement."""
    import csv

    commands = []
    prev = 0
    with open(ticks_csv, newline="") as f:
        for row in csv.DictReader(f):
            b = int(row["brake"])
            if b and not prev:
                commands.append(t0_abs_s + float(row["t_s"]))
            prev = b
    delays = []
    for tc in commands:
        later = [te for te in engagements_abs_s if te >= tc]
        if later and later[0] - tc < 0.5:
            delays.append(later[0] - tc)
    return delays


def _controller_started(events_path):
    """True once the controller's events.jsonl has its ``start`` line (its run began)."""
    try:
        with open(events_path, encoding="utf-8") as f:
            return any('"kind": "start"' in line for line in f)
    except OSError:
        return False


def run_realtime_hil(sc, out_root="runs", folder=None, plots=True, progress=True, step_s=1e-3,
                     kill_controller_at_s=None, after_kill_s=0.5, kill_signal=signal.SIGKILL,
                     repeat_signal=0, repeat_every_s=0.0003, rt_priority=DEFAULT_RT_PRIORITY):
    """Run ``sc`` in real time; returns (folder, summary).

    ``rt_priority``: SCHED_FIFO priority asked for this process (the plant loop, the
    brake emulator's thread) and the controller's (0: neither asks); what each got is in
    timing.json under ``realtime``. ``repeat_signal``: after the kill signal, send it
    that many times more, ``repeat_every_s`` apart (a second Ctrl-C during shutdown).

    ``kill_controller_at_s``: send ``kill_signal`` to the controller process that long
    into its run (after its pre-flight, from the ``start`` line of its events: how long
    start-up and pre-flight take varies with the machine's load) and keep the plant
    running for ``after_kill_s``; returns (folder, report) with the time until the
    drive was safe. SIGKILL: the drive must end the torque by itself (its heartbeat
    consumer); SIGTERM / SIGINT: the controller makes it safe on its way out.
    """
    sc.validate()
    folder = folder or new_run_folder(out_root, sc.label() + "_rt")
    os.makedirs(folder, exist_ok=True)
    ctl_folder = os.path.join(folder, "controller")
    # before the brake emulator's thread starts: threads inherit the policy
    harness_rt = request_realtime(rt_priority) if rt_priority else {"policy": "SCHED_OTHER", "priority": 0}
    rng = random.Random(sc.seed)
    params = RobotParams()
    plant = Plant(params=params, shape=make_shape(sc.shape), dt_s=sc.plant_dt_s)
    st = plant.state_dict()
    st["phi_R"] = st["phi"] + rng.uniform(0.0, 6.283185307179586)
    plant.set_state(st)
    shaft = PlantShaft(plant)
    kw = controller_config(sc)
    drive_emu = Epos2Emulator(shaft=shaft, config=EmulatorConfig(substep_s=sc.drive_substep_s, encoder_lines=1024))
    adapter = SlcanAdapter()
    try:  # the python twin, or the AVR image paced to the wall clock (--brake-board)
        brake = realtime_brake_board(sc)
    except Exception as e:
        adapter.close()
        if rt_priority:
            drop_realtime()
        rec = RunRecorder(folder)
        rec.event(0.0, "aborted", error="%s: %s" % (type(e).__name__, e))
        rec.close()
        raise
    lab_path = os.path.join(folder, "lab.toml")
    write_lab_toml(lab_path, {
        "can": {"interface": "slcan", "channel": adapter.path, "bitrate": 1000000, "node_id": 1},
        "brake": {"port": brake.path, "baudrate": 115200},
        # the emulated drive was set up (EPOS Studio) for its own encoder: pre-flight checks it
        "drive": {"master_heartbeat_ms": 10, "master_heartbeat_timeout_ms": 50,
                  "encoder_pulses": drive_emu.cfg.encoder_lines, "sdo_timeout_ms": EMULATED_DRIVE_SDO_TIMEOUT_MS},
        # the emulated drive runs on this shared, non-real-time machine too: under load it
        # falls silent for up to ~14 ms (issue 16, 48 runs), which a real EPOS2 does not
        "control": dict({"stale_after_us": EMULATED_DRIVE_STALE_US}, **kw),
        # this shared machine is no real-time host: a 20 ms stall is an overrun here
        "run": {"duration_s": sc.duration_s, "display_hz": 0.0, "overrun_ms": 20.0, "rt_priority": rt_priority},
    })
    rec = RunRecorder(folder)
    cmd = [sys.executable, "-m", "robbit.cli", "run", "--config", lab_path, "--yes", "--folder", ctl_folder,
           "--no-display"]
    log = open(os.path.join(folder, "controller.log"), "w")
    t0 = time.monotonic()
    # the controller ends with this process (host/lab.py: parent-death signal, pid watch)
    env = dict(os.environ, **{HARNESS_PID_ENV: str(os.getpid())})
    with children_without_realtime():  # it asks for its own, as from a shell
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
    samples_t, samples_x = [], []
    every = 1.0 / sc.plant_rate_hz
    next_rec = 0.0
    seen = 0
    next_step = t0
    killed_at = None
    kill_report = None
    prev_now = None  # the previous step's time: the harness's own stalls are measured too
    run_started_at = None  # when the controller's events said "start" (s since launch)
    next_start_check = 0.0
    ctl_events = os.path.join(ctl_folder, "events.jsonl")
    try:
        while proc.poll() is None or (killed_at is not None and time.monotonic() - t0 < killed_at + after_kill_s):
            if kill_controller_at_s is not None and killed_at is None:
                elapsed = time.monotonic() - t0
                if run_started_at is None and elapsed >= next_start_check:
                    next_start_check = elapsed + 0.01  # a file read every 10 ms, not every step
                    if _controller_started(ctl_events):
                        run_started_at = elapsed
                if run_started_at is not None and elapsed >= run_started_at + kill_controller_at_s:
                    proc.send_signal(kill_signal)
                    killed_at = time.monotonic() - t0
                    for _ in range(repeat_signal):  # more of the same, during the controller's shutdown
                        time.sleep(repeat_every_s)
                        proc.send_signal(kill_signal)
                    kill_report = {"signal": signal.Signals(kill_signal).name, "killed_at_s": round(killed_at, 4),
                                   "run_started_at_s": round(run_started_at, 4),
                                   "drive_safe_after_ms": None,
                                   # the longest gap between two of this loop's 1 ms polls
                                   # from the kill to the safe drive: the measurement's own
                                   # stall (a host that stops this process), not the controller's
                                   "harness_poll_gap_ms": 0.0,
                                   "current_at_kill_mA": round(drive_emu.current_mA, 1),
                                   "drive_enabled_at_kill": drive_emu.state == cia402.OPERATION_ENABLED}
                    rec.event(killed_at, "controller_killed")
            next_step += step_s
            delay = next_step - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            now = time.monotonic() - t0
            if killed_at is not None and kill_report["drive_safe_after_ms"] is None and prev_now is not None:
                gap_ms = round((now - max(prev_now, killed_at)) * 1e3, 1)
                kill_report["harness_poll_gap_ms"] = max(kill_report["harness_poll_gap_ms"], gap_ms)
            prev_now = now
            for can_id, data in adapter.recv_frames():
                drive_emu.notify(can_id, data, now)
            block = brake.block_inserted  # the board thread's latest: no wait on its lock
            plant.set_block(block)
            drive_emu.advance(now)
            for _, can_id, data in drive_emu.take_frames():
                adapter.send_frame(can_id, data)
            if now >= next_rec:
                next_rec += every
                rec.plant.append((now, plant.x, plant.y, plant.phi, plant.dx, plant.rel_speed_rad_s,
                                  shaft.flywheel_torque_Nm, plant.normal_force_N, plant.tangential_force_N,
                                  plant.phase, int(block)))
                samples_t.append(now)
                samples_x.append(plant.x)
            while seen < len(plant.engagement_details):
                e = plant.engagement_details[seen]
                seen += 1
                rec.hops.append((seen, e.t_s, e.ideal_impulse_Nms, sc.impulse_limit_Nms, e.rel_speed_before_rad_s))
            if (killed_at is not None and kill_report["drive_safe_after_ms"] is None
                    and (drive_emu.silent or (drive_emu.state != cia402.OPERATION_ENABLED
                                              and abs(drive_emu.current_mA) < 1.0))):
                kill_report["drive_safe_after_ms"] = round((now - killed_at) * 1e3, 1)
                kill_report["drive_error"] = "0x%04X" % drive_emu.fault_code
                rec.event(now, "drive_safe", after_ms=kill_report["drive_safe_after_ms"])
            if now > sc.duration_s + 60.0:
                proc.terminate()
    finally:
        if proc.poll() is None:
            proc.terminate()
        proc.wait(timeout=10)
        log.close()
        failed = brake_board_failure(brake)
        if failed:  # the pty closed with it: the controller saw its port vanish
            rec.event(time.monotonic() - t0, "aborted", error=failed)
        rec.close()
        adapter.close()
        brake.close()
        if rt_priority:
            drop_realtime()
    if failed:
        from sim_plant.avr_board import AvrBoardError

        write_json_atomic(os.path.join(folder, "timing.json"), dict(brake_timing(sc, brake), error=failed,
                                                                    controller_exit=proc.returncode))
        raise AvrBoardError("%s; the controller (exit %s) saw its brake port vanish, its recording is in %s"
                            % (brake.error, proc.returncode, ctl_folder))
    if kill_controller_at_s is not None and killed_at is None:
        raise RuntimeError("the controller process ended (exit %s) before it had run %.2f s: nothing was killed; "
                           "see %s" % (proc.returncode, kill_controller_at_s, os.path.join(folder, "controller.log")))
    if killed_at is not None:
        with brake.lock:
            kill_report["brake_block_inserted_at_end"] = bool(brake.emu.block_inserted)
            kill_report["brake_commanded_released"] = brake.emu.release_commanded
        kill_report["controller_exit"] = proc.returncode
        write_json_atomic(os.path.join(folder, "kill.json"), kill_report)
        return folder, kill_report
    if proc.returncode not in (0, 6):  # 6: the run ended in a fault; its folder tells which
        with open(os.path.join(folder, "controller.log")) as f:
            tail = f.read()[-2000:]
        raise RuntimeError("controller process exited with %d:\n%s" % (proc.returncode, tail))
    with open(os.path.join(ctl_folder, "timing.json")) as f:
        ctl_timing = json.load(f)
    # hops of the hopping phase only: the controller started at its t0 (absolute monotonic)
    start_s = ctl_timing["t0_monotonic_s"] - t0
    eng = [(e.t_s - start_s, e.ideal_impulse_Nms, e.rel_speed_before_rad_s)
           for e in plant.engagement_details if e.t_s >= start_s]
    i0 = next((i for i, t in enumerate(samples_t) if t >= start_s), 0)
    ts = [t - start_s for t in samples_t[i0:]]
    delays = brake_delays(os.path.join(ctl_folder, "ticks.csv"), ctl_timing["t0_monotonic_s"],
                          [e.t_s + t0 for e in plant.engagement_details])
    delays_ms = sorted(d * 1e3 for d in delays)
    hops = hop_count([e for e in plant.engagement_details if e.t_s >= start_s], plant.flew_since_engagement)
    summary = summarize(ts, samples_x[i0:], eng, sc.impulse_limit_Nms, ctl_timing.get("faults", []), hops=hops, extra={
        "motor_torque_Nm": sc.motor_torque_Nm, "shape": sc.shape, "runtime": sc.runtime, "clock": "realtime",
        "seed": sc.seed, "brake_commands": ctl_timing.get("hops"), "brake_board": sc.brake_board,
        "brake_latency_compensation_ms": sc.brake_latency_ms,
    })
    timing = {k: ctl_timing[k] for k in ctl_timing if k.startswith("period_error") or k == "ticks"}
    timing["brake_command_to_engagement_ms"] = {
        "n": len(delays_ms),
        "median": round(delays_ms[len(delays_ms) // 2], 2) if delays_ms else None,
        "max": round(delays_ms[-1], 2) if delays_ms else None,
    }
    timing["realtime"] = {"harness": harness_rt, "controller": ctl_timing.get("realtime")}
    timing["realtime_factor"] = 1.0
    timing.update(brake_timing(sc, brake))
    timing["wall_s"] = round(time.monotonic() - t0, 3)
    write_json_atomic(os.path.join(folder, "summary.json"), summary)
    write_json_atomic(os.path.join(folder, "timing.json"), timing)
    if plots:
        from hil.plots import plot_run

        plot_run(folder)
    return folder, summary
