"""The real-time HIL's kill measurement: the controller process stopped mid-run by a
signal, and how long the emulated drive took to be safe (kill.json).

SIGKILL: the drive must end the torque by itself (its consumer of the controller's
heartbeat); SIGTERM / SIGINT: the controller makes it safe on its way out.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from typing import Any

from firmware.epos2 import cia402
from hil.wall_devices import WallDevices, WallPacer
from host.recording import RunRecorder, write_json_atomic


def _controller_started(events_path: str) -> bool:
    """True once the controller's events.jsonl has its ``start`` line (its run began)."""
    try:
        with open(events_path, encoding="utf-8") as f:
            return any('"kind": "start"' in line for line in f)
    except OSError:  # not written yet: the controller is still starting up
        return False



class KillMeasurement:
    """The controller stopped mid-run by a signal, and how long the drive took to be safe.

    ``at_s`` [s] into the controller's run (from the ``start`` line of its events,
    ``events_path``: how long start-up and pre-flight take varies with the machine's
    load), send ``sig``, then ``repeat`` more of it ``repeat_every_s`` [s] apart (a
    second Ctrl-C during shutdown); the plant keeps running ``after_kill_s`` [s] after.
    ``report`` (kill.json) says when, what the drive did and when it was safe.
    """

    START_CHECK_EVERY_S = 0.01  # a file read every 10 ms, not every step

    def __init__(self, at_s: float, sig: int = signal.SIGKILL, repeat: int = 0, repeat_every_s: float = 0.0003,
                 after_kill_s: float = 0.5, events_path: str = "") -> None:
        self.at_s = at_s
        self.sig = sig
        self.repeat = repeat
        self.repeat_every_s = repeat_every_s
        self.after_kill_s = after_kill_s
        self.events_path = events_path
        self.run_started_at: float | None = None  # when the controller's events said "start" (s since launch)
        self.killed_at: float | None = None
        self.report: dict[str, Any] | None = None
        self._next_start_check = 0.0

    def keeps_running(self, elapsed_s: float) -> bool:
        """True while the plant must run on after the kill (the controller is gone)."""
        return self.killed_at is not None and elapsed_s < self.killed_at + self.after_kill_s

    def poll(self, proc: subprocess.Popen, pacer: WallPacer, devices: WallDevices, rec: RunRecorder) -> None:
        """Before a step: watch for the controller's start, and send the signal when due."""
        if self.killed_at is not None:
            return
        elapsed = pacer.elapsed()
        if self.run_started_at is None and elapsed >= self._next_start_check:
            self._next_start_check = elapsed + self.START_CHECK_EVERY_S
            if _controller_started(self.events_path):
                self.run_started_at = elapsed
        if self.run_started_at is not None and elapsed >= self.run_started_at + self.at_s:
            self._kill(proc, pacer, devices, rec)

    def _kill(self, proc: subprocess.Popen, pacer: WallPacer, devices: WallDevices, rec: RunRecorder) -> None:
        started_at = self.run_started_at
        assert started_at is not None  # poll() kills only once the controller's run has started
        proc.send_signal(self.sig)
        self.killed_at = killed_at = pacer.elapsed()
        for _ in range(self.repeat):  # more of the same, during the controller's shutdown
            time.sleep(self.repeat_every_s)
            proc.send_signal(self.sig)
        drive = devices.drive_emu
        self.report = {"signal": signal.Signals(self.sig).name, "killed_at_s": round(killed_at, 4),
                       "run_started_at_s": round(started_at, 4),
                       "drive_safe_after_ms": None,
                       # the longest gap between two of the plant loop's 1 ms polls from
                       # the kill to the safe drive: the measurement's own stall (a host
                       # that stops this process), not the controller's
                       "harness_poll_gap_ms": 0.0,
                       "current_at_kill_mA": round(drive.current_mA, 1),
                       "drive_enabled_at_kill": drive.state == cia402.OPERATION_ENABLED}
        rec.event(killed_at, "controller_killed")

    def _measuring(self) -> tuple[dict[str, Any], float] | None:
        """(the report, when the controller was killed [s]) from the kill until the drive
        is safe; None before the kill and after the safe drive."""
        report, killed_at = self.report, self.killed_at
        if report is None or killed_at is None or report["drive_safe_after_ms"] is not None:
            return None
        return report, killed_at

    def note_poll(self, prev_now: float | None, now: float) -> None:
        """A plant step at ``now`` [s] after one at ``prev_now``: the gap since the kill."""
        measuring = self._measuring()
        if measuring is not None and prev_now is not None:
            report, killed_at = measuring
            gap_ms = round((now - max(prev_now, killed_at)) * 1e3, 1)
            report["harness_poll_gap_ms"] = max(report["harness_poll_gap_ms"], gap_ms)

    def check_safe(self, now: float, devices: WallDevices, rec: RunRecorder) -> None:
        """After a step at ``now`` [s]: note the first safe drive after the kill."""
        measuring = self._measuring()
        if measuring is not None and devices.robot.drive_safe():
            report, killed_at = measuring
            report["drive_safe_after_ms"] = round((now - killed_at) * 1e3, 1)
            report["drive_error"] = "0x%04X" % devices.drive_emu.fault_code
            rec.event(now, "drive_safe", after_ms=report["drive_safe_after_ms"])

    def finish(self, devices: WallDevices, returncode: int | None, folder: str) -> dict[str, Any]:
        """kill.json in ``folder``, with the brake's end state; returns the report.
        RuntimeError when the controller ended before it could be killed."""
        if self.report is None:
            raise RuntimeError("the controller process ended (exit %s) before it had run %.2f s: nothing was "
                               "killed; see %s" % (returncode, self.at_s, os.path.join(folder, "controller.log")))
        brake = devices.brake
        with brake.lock:
            self.report["brake_block_inserted_at_end"] = bool(brake.emu.block_inserted)
            self.report["brake_commanded_released"] = brake.emu.release_commanded
        self.report["controller_exit"] = returncode
        write_json_atomic(os.path.join(folder, "kill.json"), self.report)
        return self.report
