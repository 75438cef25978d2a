"""The rehearsal rig's motion capture: the plant's truth as OptiTrack Motive exports it,
one take a run, so that a whole campaign (robbit campaign) runs on one machine.

The rig learns "between runs" from the drive, as the lab does from the robot: a series
ends each run in the safe state (the drive disabled: CiA 402 not Operation Enabled) and
commissions the drive afresh for the next one once the operator pressed Enter
(hil/campaign/session.py). So when the emulated drive becomes Operation Enabled the
plant is put back at rest on the start mark (the operator has carried the robot back)
and a take starts; when it leaves Operation Enabled the take ends and is written, at
``rate_hz`` (Motive's 250 Hz), by ``analysis.tracking.motive.write_motive_csv`` into
the folder that the rig's lab configuration names under ``[tracking] folder``, beside it
``<take>.truth.json`` (the rig's own record: when the brake board was told to engage,
in the take's clock).
"""

from __future__ import annotations

import os
import threading
import time
from typing import Any

from analysis.tracking.motive import AxisMapping, write_motive_csv
from firmware.epos2 import cia402
from hil.summary import interpolate

Event = tuple[str, str]


class RigTakes:
    """Takes of ``robot`` (a hil.robot.SimulatedRobot) into ``folder`` (module doc)."""

    def __init__(self, robot: Any, folder: str, mapping: AxisMapping | None = None, rate_hz: float = 250.0) -> None:
        os.makedirs(folder, exist_ok=True)
        self.robot = robot
        self.folder = folder
        self.mapping = mapping or AxisMapping()
        self.rate_hz = rate_hz
        self.count = 0
        self._enabled = False
        self._rows: list[tuple[float, float, float, float]] | None = None  # (rig t [s], x, y, phi) of the take
        self._t0 = 0.0
        self._block_in: list[float] = []  # rig times [s] the board was told to engage, this take
        self._block = False
        self._started = ""
        self._writers: list[threading.Thread] = []

    def step(self, now: float) -> list[Event]:
        """After each plant step at rig time ``now`` [s]: the enable / disable edges, one sample."""
        events: list[Event] = []
        enabled = self.robot.drive.state == cia402.OPERATION_ENABLED
        if enabled and not self._enabled:
            self.robot.put_at_rest()
            self._begin(now)
            events.append(("take", "the drive is enabled: the plant is back at rest on the start mark; take %d "
                                   "recording" % self.count))
        elif self._enabled and not enabled:
            events.append(("take", "the drive is disabled: take %d written to %s" % (self.count, self._end())))
        self._enabled = enabled
        if self._rows is not None:
            p = self.robot.plant
            self._rows.append((now, p.x, p.y, p.phi))
            engage = self._engage_commanded()
            if engage and not self._block:
                self._block_in.append(now)
            self._block = engage
        return events

    def _engage_commanded(self) -> bool:
        """Whether the board's servo target is the engaged angle, as of now; the last
        answer while the board's thread holds its lock (the plant loop never waits)."""
        brake = self.robot.brake
        lock = getattr(brake, "lock", None)
        if lock is None:
            return not brake.release_commanded
        if lock.acquire(blocking=False):
            try:
                return not brake.emu.release_commanded
            finally:
                lock.release()
        return self._block

    def _begin(self, now: float) -> None:
        self.count += 1
        self._rows, self._t0, self._block_in, self._block = [], now, [], False
        self._started = time.strftime("%Y-%m-%d %I.%M.%S.000 %p")

    def _end(self) -> str:
        """Hand the take to a writer thread (the plant loop must not wait); its path."""
        rows, self._rows = self._rows or [], None
        name = "Take %s %03d" % (time.strftime("%Y-%m-%d %H.%M.%S"), self.count)
        path = os.path.join(self.folder, name + ".csv")
        w = threading.Thread(target=self._write, args=(path, name, rows, self._t0, list(self._block_in),
                                                       self._started), name="rig-take-writer")
        w.start()
        self._writers.append(w)
        return path

    def _write(self, path: str, name: str, rows: list[tuple[float, float, float, float]], t0: float,
               block_in: list[float], started: str) -> None:
        """The take at ``rate_hz``, interpolated from the plant steps, and its truth."""
        from atomic_io import write_json_atomic

        if len(rows) < 2:
            return
        t = [r[0] for r in rows]
        n = int((t[-1] - t0) * self.rate_hz) + 1
        grid = [t0 + k / self.rate_hz for k in range(n)]
        cols = [[interpolate(t, [r[i] for r in rows], g) for g in grid] for i in (1, 2, 3)]
        write_json_atomic(os.path.join(self.folder, name + ".truth.json"),
                          {"take": os.path.basename(path), "rate_hz": self.rate_hz, "frames": n,
                           "engage_commanded_s": [round(b - t0, 6) for b in block_in],
                           "time_base": "s since the take's first frame (Motive's Time column)"})
        write_motive_csv(path, [g - t0 for g in grid], cols[0], cols[1], cols[2], self.mapping, self.rate_hz,
                         take_name=name, start_time=started)

    def close(self) -> None:
        """Write a take still recording, then wait for the writers."""
        if self._rows is not None:
            self._end()
        for w in self._writers:
            w.join(timeout=10.0)
