"""Real-time HIL: the plant paced by the wall clock, the controller in its own process
on python-can's ``slcan`` interface and a pty brake port -- exactly as ``robbit run``
drives the USB adapters in the lab.

The emulated robot behind its ptys is hil/wall_devices.py's ``WallDevices`` (the
rehearsal rig's too); this module is its driver for a measured run: it writes a lab
configuration naming the ptys, starts ``robbit run`` on it, steps the devices to the
wall clock until the controller ends, optionally stops the controller mid-run by a
signal (``hil.kill_measurement.KillMeasurement``), and summarises the run from both sides' recordings.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import time
from typing import Any

from hil.kill_measurement import KillMeasurement
from hil.realtime_brake import brake_board_failure, brake_timing
from hil.robot import plant_summary
from hil.scenario import Scenario
from hil.summary import hop_count, summarize
from hil.wall_devices import EMULATED_DRIVE_SDO_TIMEOUT_MS, WallDevices, WallPacer, write_lab_toml
from host.lab import HARNESS_PID_ENV
from host.realtime import children_without_realtime, drop_realtime, request_realtime
from host.recording import RunRecorder, new_run_folder, write_json_atomic

log = logging.getLogger(__name__)

__all__ = ["DEFAULT_RT_PRIORITY", "EMULATED_DRIVE_SDO_TIMEOUT_MS", "EMULATED_DRIVE_STALE_US", "KillMeasurement",
           "RealtimeHil", "brake_delays", "run_realtime_hil", "write_lab_toml"]

# SCHED_FIFO priority of the plant loop and of the controller (host/lab_config.py's
# default): both below the kernel's interrupt threads
DEFAULT_RT_PRIORITY = 40
# staleness bound of the real-time HIL's controller (the lab default is 10 ms; a
# scenario's own controller setting wins): as the 20 ms overrun bound below
EMULATED_DRIVE_STALE_US = 20000


def brake_delays(ticks_csv: str, t0_abs_s: float, engagements_abs_s: list[float]) -> list[float]:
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



class RealtimeHil:
    """One real-time run of ``sc`` into ``folder``, in phases: ``start()`` (the devices,
    lab.toml, the recorder, ``robbit run`` as a child), ``serve()`` (the plant loop
    until the controller ends, ``kill`` measured on the way), ``stop()`` (the child
    ended, everything closed) and ``finish()`` (the outcome: summary or kill report).

    ``step_s``: the plant loop's step [s]. ``rt_priority``: SCHED_FIFO priority asked
    for this process and the controller's (0: neither asks).
    """

    def __init__(self, sc: Scenario, folder: str, step_s: float = 1e-3, rt_priority: int = DEFAULT_RT_PRIORITY,
                 kill: KillMeasurement | None = None) -> None:
        self.sc = sc
        self.folder = folder
        self.ctl_folder = os.path.join(folder, "controller")
        self.step_s = step_s
        self.rt_priority = rt_priority
        self.kill = kill
        self.harness_rt: dict[str, Any] = {"policy": "SCHED_OTHER", "priority": 0}
        self.devices: WallDevices | None = None
        self.rec: RunRecorder | None = None
        self.pacer: WallPacer | None = None
        self.proc: subprocess.Popen[bytes] | None = None
        self.failed: str | None = None  # what ended the brake board early
        self.aborted: str | None = None  # what ended serve() early (Ctrl-C), for events.jsonl
        self._log: Any = None

    def start(self) -> None:
        """Build the devices, write lab.toml, open the recorder, start the controller;
        leaves nothing open when it raises."""
        # before the brake emulator's thread starts: threads inherit the policy
        if self.rt_priority:
            self.harness_rt = request_realtime(self.rt_priority)
        try:  # the python twin, or the AVR image paced to the wall clock (--brake-board)
            self.devices = WallDevices(self.sc)
        except Exception as e:
            if self.rt_priority:
                drop_realtime()
            rec = RunRecorder(self.folder)
            rec.event(0.0, "aborted", error="%s: %s" % (type(e).__name__, e))
            rec.close()
            raise
        try:
            lab_path = os.path.join(self.folder, "lab.toml")
            write_lab_toml(lab_path, self._lab_sections())
            self.rec = RunRecorder(self.folder)
            self.devices.record_to(self.rec)
            self._start_controller(lab_path)
        except BaseException:
            self.stop()
            raise

    def _lab_sections(self) -> dict[str, dict[str, Any]]:
        d = self.devices
        assert d is not None  # start() builds them first
        return {
            "can": {"interface": "slcan", "channel": d.adapter.path, "bitrate": 1000000, "node_id": 1},
            "brake": {"port": d.brake.path, "baudrate": 115200},
            # the emulated drive was set up (EPOS Studio) for its own encoder: pre-flight checks it
            "drive": {"master_heartbeat_ms": 10, "master_heartbeat_timeout_ms": 50,
                      "encoder_pulses": d.drive_emu.cfg.encoder_lines, "sdo_timeout_ms": EMULATED_DRIVE_SDO_TIMEOUT_MS},
            # the emulated drive runs on this shared, non-real-time machine too: under load it
            # falls silent for up to ~14 ms (issue 16, 48 runs), which a real EPOS2 does not
            "control": dict({"stale_after_us": EMULATED_DRIVE_STALE_US}, **d.control),
            # this shared machine is no real-time host: a 20 ms stall is an overrun here
            "run": {"duration_s": self.sc.duration_s, "display_hz": 0.0, "overrun_ms": 20.0,
                    "rt_priority": self.rt_priority},
        }

    def _start_controller(self, lab_path: str) -> None:
        cmd = [sys.executable, "-m", "robbit.cli", "run", "--config", lab_path, "--yes", "--folder",
               self.ctl_folder, "--no-display"]
        self._log = open(os.path.join(self.folder, "controller.log"), "w")
        self.pacer = WallPacer(self.step_s)  # the run's t0: the plant's time is the controller's launch
        # the controller ends with this process (host/lab.py: parent-death signal, pid watch)
        env = dict(os.environ, **{HARNESS_PID_ENV: str(os.getpid())})
        log.debug("starting the controller: %s", " ".join(cmd))
        with children_without_realtime():  # it asks for its own, as from a shell
            self.proc = subprocess.Popen(cmd, stdout=self._log, stderr=subprocess.STDOUT, env=env)

    def serve(self) -> None:
        """Step the devices to the wall clock until the controller has ended (and, after
        a kill, the plant has run on ``after_kill_s``)."""
        proc, pacer, devices, rec, kill = self.proc, self.pacer, self.devices, self.rec, self.kill
        assert proc is not None and pacer is not None and devices is not None and rec is not None, "start() first"
        prev_now: float | None = None  # the previous step's time: the harness's own stalls are measured too
        while proc.poll() is None or (kill is not None and kill.keeps_running(pacer.elapsed())):
            if kill is not None:
                kill.poll(proc, pacer, devices, rec)
            now = pacer.wait()
            if kill is not None:
                kill.note_poll(prev_now, now)
            prev_now = now
            devices.step(now)
            if kill is not None:
                kill.check_safe(now, devices, rec)
            if now > self.sc.duration_s + 60.0:
                proc.terminate()

    def stop(self) -> None:
        """End the controller (if it still runs) and close the recorder and the devices;
        ``failed`` says whether the brake board ended early. Either that or ``aborted``
        (the run was interrupted) goes into events.jsonl as an ``aborted`` event."""
        devices = self.devices
        assert devices is not None  # start() builds them before anything can need stopping
        try:
            if self.proc is not None:
                if self.proc.poll() is None:
                    self.proc.terminate()
                try:
                    self.proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    log.warning("the controller (pid %d) did not end 10 s after SIGTERM: killed", self.proc.pid)
                    self.proc.kill()
                    self.proc.wait()
            if self._log is not None:
                self._log.close()
            self.failed = brake_board_failure(devices.brake)
            if self.rec is not None:
                # a failed board: the pty closed with it, the controller saw its port vanish
                error = self.failed or self.aborted
                if error:
                    self.rec.event(self.pacer.elapsed() if self.pacer else 0.0, "aborted", error=error)
                self.rec.close()
        finally:
            devices.close()
            if self.rt_priority:
                drop_realtime()

    def finish(self, plots: bool = True) -> tuple[str, dict[str, Any]]:
        """The outcome after ``stop()``: (folder, kill report) with a kill, else (folder,
        summary) with summary.json and timing.json written (and the plots)."""
        proc, pacer, devices = self.proc, self.pacer, self.devices
        assert proc is not None and pacer is not None and devices is not None, "start() first"
        returncode = proc.returncode
        if self.failed:
            from sim_plant.avr_board import AvrBoardError

            write_json_atomic(os.path.join(self.folder, "timing.json"),
                              dict(brake_timing(self.sc, devices.brake), error=self.failed,
                                   controller_exit=returncode))
            raise AvrBoardError("%s; the controller (exit %s) saw its brake port vanish, its recording is in %s"
                                % (devices.brake.error, returncode, self.ctl_folder))
        if self.kill is not None:
            return self.folder, self.kill.finish(devices, returncode, self.folder)
        if returncode not in (0, 6):  # 6: the run ended in a fault; its folder tells which
            with open(os.path.join(self.folder, "controller.log")) as f:
                tail = f.read()[-2000:]
            raise RuntimeError("controller process exited with %d:\n%s" % (returncode, tail))
        with open(os.path.join(self.ctl_folder, "timing.json")) as f:
            ctl_timing = json.load(f)
        # hops of the hopping phase only: the controller started at its t0 (absolute monotonic)
        start_s = ctl_timing["t0_monotonic_s"] - pacer.t0
        summary = self._summary(devices, ctl_timing, start_s)
        write_json_atomic(os.path.join(self.folder, "summary.json"), summary)
        write_json_atomic(os.path.join(self.folder, "timing.json"), self._timing(devices, pacer, ctl_timing))
        if plots:
            from hil.plots import plot_run

            plot_run(self.folder)
        return self.folder, summary

    def _summary(self, devices: WallDevices, ctl_timing: dict[str, Any], start_s: float) -> dict[str, Any]:
        """summary.json: the hopping phase from ``start_s`` [s since launch] on."""
        sc, plant = self.sc, devices.plant
        eng = [(e.t_s - start_s, e.ideal_impulse_Nms, e.rel_speed_before_rad_s)
               for e in plant.engagement_details if e.t_s >= start_s]
        samples = devices.samples
        i0 = next((i for i, (t, _) in enumerate(samples) if t >= start_s), 0)
        ts = [t - start_s for t, _ in samples[i0:]]
        xs = [x for _, x in samples[i0:]]
        hops = hop_count([e for e in plant.engagement_details if e.t_s >= start_s], plant.flew_since_engagement)
        return summarize(ts, xs, eng, sc.impulse_limit_Nms, ctl_timing.get("faults", []), hops=hops, extra={
            "motor_torque_Nm": sc.motor_torque_Nm, "shape": sc.shape, "runtime": sc.runtime, "clock": "realtime",
            "seed": sc.seed, "brake_commands": ctl_timing.get("hops"), "brake_board": sc.brake_board,
            "brake_latency_compensation_ms": sc.brake_latency_ms, **plant_summary(sc),
        })

    def _timing(self, devices: WallDevices, pacer: WallPacer, ctl_timing: dict[str, Any]) -> dict[str, Any]:
        """timing.json: the controller's period errors, brake command to engagement,
        the scheduling both sides got, the brake board's pacing."""
        t0 = pacer.t0
        delays = brake_delays(os.path.join(self.ctl_folder, "ticks.csv"), ctl_timing["t0_monotonic_s"],
                              [e.t_s + t0 for e in devices.plant.engagement_details])
        delays_ms = sorted(d * 1e3 for d in delays)
        timing = {k: ctl_timing[k] for k in ctl_timing if k.startswith("period_error") or k == "ticks"}
        timing["brake_command_to_engagement_ms"] = {
            "n": len(delays_ms),
            "median": round(delays_ms[len(delays_ms) // 2], 2) if delays_ms else None,
            "max": round(delays_ms[-1], 2) if delays_ms else None,
        }
        timing["realtime"] = {"harness": self.harness_rt, "controller": ctl_timing.get("realtime")}
        timing["realtime_factor"] = 1.0
        timing.update(brake_timing(self.sc, devices.brake))
        timing["wall_s"] = round(time.monotonic() - t0, 3)
        return timing


def run_realtime_hil(sc: Scenario, out_root: str = "runs", folder: str | None = None, plots: bool = True,
                     progress: bool = True, step_s: float = 1e-3, kill_controller_at_s: float | None = None,
                     after_kill_s: float = 0.5, kill_signal: int = signal.SIGKILL, repeat_signal: int = 0,
                     repeat_every_s: float = 0.0003,
                     rt_priority: int = DEFAULT_RT_PRIORITY) -> tuple[str, dict[str, Any]]:
    """Run ``sc`` in real time; returns (folder, summary).

    ``rt_priority``: SCHED_FIFO priority asked for this process (the plant loop, the
    brake emulator's thread) and the controller's (0: neither asks); what each got is in
    timing.json under ``realtime``. ``repeat_signal``: after the kill signal, send it
    that many times more, ``repeat_every_s`` apart (a second Ctrl-C during shutdown).
    ``progress`` is accepted for the runners' common signature (nothing is printed).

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
    kill = None
    if kill_controller_at_s is not None:
        kill = KillMeasurement(kill_controller_at_s, kill_signal, repeat_signal, repeat_every_s, after_kill_s,
                               os.path.join(folder, "controller", "events.jsonl"))
    hil = RealtimeHil(sc, folder, step_s=step_s, rt_priority=rt_priority, kill=kill)
    hil.start()
    try:
        hil.serve()
    except BaseException as exc:  # Ctrl-C above all: no summary.json, so say why beside it
        hil.aborted = "%s: %s" % (type(exc).__name__, str(exc) or "interrupted (Ctrl-C)")
        raise
    finally:
        hil.stop()
    return hil.finish(plots)
