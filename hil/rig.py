"""The rehearsal rig: the emulated robot as the lab PC sees the real one.

The EPOS2 emulator sits behind an emulated LAWICEL USB-CAN adapter (``SlcanAdapter``
on a pseudo-terminal), the Arduino brake emulator on another pseudo-terminal, and the
rigid-body plant is stepped to the wall clock. ``lab_sections()`` gives the lab
configuration that points ``robbit run`` at them; the controller is whatever opens
those ports -- normally the very same interactive ``robbit run`` used in the lab.

Faults from ``hil.faults`` are injected ``fault_at_s`` after the controller first
commands torque (the start of its hopping phase), at the device or bus level, as in
the lock-step harness; transient ones clear after their duration.

With a takes folder the rig also serves a campaign (robbit campaign): the plant back at
rest on the start mark each time the drive is enabled again after a run, and each run's
plant truth written as a Motive take (hil/rig_takes.py).
"""

from __future__ import annotations

import os
import stat
import tempfile
from typing import Any, Callable, Sequence

from hil.faults import make_fault
from hil.rig_takes import RigTakes
from hil.scenario import Scenario, ScenarioError
from hil.wall_devices import EMULATED_DRIVE_SDO_TIMEOUT_MS, Event, WallDevices, WallPacer

# faults that need the lock-step rig's own controller-side objects
RIG_UNSUPPORTED: dict[str, str] = {}


def ask_realtime_priority(priority: int = 10) -> str:
    """SCHED_FIFO for this process (the plant loop and, started after, the brake
    thread): the emulated robot keeps its timing however busy the PC is. Returns a
    short text of what was granted."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return "SCHED_FIFO priority %d" % priority
    except (AttributeError, OSError) as e:
        return "normal scheduling (SCHED_FIFO refused: %s; grant it with an rtprio limit in " \
               "/etc/security/limits.conf)" % (getattr(e, "strerror", None) or e)


def check_faults(names: Sequence[str], fault_at_s: float, duration_s: float | None = None) -> None:
    """ScenarioError for a name the rig cannot inject or a time after the run's end."""
    for name in names:
        make_fault_or_error(name)
        if name in RIG_UNSUPPORTED:
            raise ScenarioError("fault %s cannot be injected into the rig: %s" % (name, RIG_UNSUPPORTED[name]))
    if names and duration_s is not None and fault_at_s >= duration_s:
        raise ScenarioError("fault at %.3f s is not before the run's end (%.3f s): it would never be injected; "
                            "lower the fault time or lengthen the run" % (fault_at_s, duration_s))


def make_fault_or_error(name: str, seed: int = 0) -> Any:
    """The ``hil.faults`` fault ``name``; ScenarioError for an unknown name."""
    try:
        return make_fault(name, seed)
    except ValueError as e:
        raise ScenarioError(str(e)) from None


def runtime_folder() -> str:
    """Where the rig's port links live: $XDG_RUNTIME_DIR/robbit (a per-user folder the
    OS empties at logout and boot), else /tmp/robbit-UID."""
    base = os.environ.get("XDG_RUNTIME_DIR")
    if base and os.path.isdir(base) and os.access(base, os.W_OK):
        return os.path.join(base, "robbit")
    return os.path.join(tempfile.gettempdir(), "robbit-%d" % os.getuid())


class PortLinks:
    """Stable names for the rig's ptys that exist only while the rig runs: symbolic
    links ``name`` -> target in a folder of their own under runtime_folder(), removed
    by ``close()``. A lab file written while the rig ran names these, so once it has
    stopped the file names nothing (and robbit run says the rig is not running) rather
    than pty numbers that other terminals may have taken."""

    def __init__(self, targets: dict[str, str]) -> None:
        base = runtime_folder()
        os.makedirs(base, mode=0o700, exist_ok=True)
        st = os.lstat(base)
        if stat.S_ISLNK(st.st_mode) or st.st_uid != os.getuid():  # not ours (a shared /tmp)
            base = tempfile.gettempdir()
        self.folder = tempfile.mkdtemp(prefix="rig-%d-" % os.getpid(), dir=base)
        self.paths: dict[str, str] = {}
        for name, target in targets.items():
            link = os.path.join(self.folder, name)
            os.symlink(target, link)
            self.paths[name] = link

    def close(self) -> None:
        """Remove the links and their folder (idempotent; what is gone already is fine)."""
        for link in self.paths.values():
            try:
                os.unlink(link)
            except FileNotFoundError:
                pass
        try:
            os.rmdir(self.folder)
        except OSError:
            pass


class EmulatedRobot:
    """The rig: the wall-clock robot (``devices``, hil/wall_devices.py) with the
    faults ``faults`` (names) injected ``fault_at_s`` [s] after the first torque,
    paced in steps of ``step_s`` [s] (see module doc)."""

    # a step due more than this long ago (a busy PC): the rig counts from now again
    RESYNC_BEHIND_S = 0.1

    def __init__(self, sc: Scenario, faults: Sequence[str] = (), fault_at_s: float = 1.5,
                 step_s: float = 1e-3, takes_folder: str | None = None) -> None:
        sc.validate()
        check_faults(faults, fault_at_s)
        self.sc = sc
        self.step_s = step_s
        self.devices = WallDevices(sc, [make_fault_or_error(n, sc.seed) for n in faults], fault_at_s)
        self.adapter = self.devices.adapter
        self.brake = self.devices.brake
        self.links = PortLinks({"can": self.adapter.path, "brake": self.brake.path})
        # the plant's truth as Motive takes, one a run (hil/rig_takes.py), when a folder is given
        self.takes = None if takes_folder is None else RigTakes(self.devices.robot, takes_folder)

    @property
    def torque_at_s(self) -> float | None:
        """Rig time [s] of the controller's first torque command (None before); setting
        it stands in for a controller (the faults count from it)."""
        return self.devices.torque_at_s

    @torque_at_s.setter
    def torque_at_s(self, t_s: float | None) -> None:
        self.devices.torque_at_s = t_s

    @property
    def brake_failed(self) -> str | None:
        """What ended the brake board (a simulator that died), once a step saw it."""
        return self.devices.brake_failed

    def lab_sections(self, record: str = "runs", display_hz: float = 5.0) -> dict[str, dict[str, Any]]:
        """The lab configuration (sections of lab.toml) that points at this rig, by the
        port links that exist only while it runs (PortLinks)."""
        return {
            "can": {"interface": "slcan", "channel": self.links.paths["can"], "bitrate": 1000000, "node_id": 1},
            "brake": {"port": self.links.paths["brake"], "baudrate": 115200},
            # heartbeat supervision on, both ways, as on the robot; the rig shares a PC that
            # is no real-time host, where a 35 ms gap in the drive's heartbeat is load, not a
            # lost drive: the consumers wait 100 ms here, the drive 200 ms for ours (lab
            # defaults: 35 ms, TPDO 20 ms, 50 ms), and an SDO answer as long as in the
            # real-time HIL (the lab's: 100 ms)
            "drive": {"heartbeat_ms": 10, "heartbeat_timeout_us": 100000, "tpdo_timeout_us": 100000,
                      "master_heartbeat_ms": 10, "master_heartbeat_timeout_ms": 200,
                      "encoder_pulses": self.devices.drive_emu.cfg.encoder_lines,
                      "sdo_timeout_ms": EMULATED_DRIVE_SDO_TIMEOUT_MS},
            "control": dict(self.devices.control),
            "run": {"duration_s": self.sc.duration_s, "record": record, "display_hz": display_hz,
                    # a shared PC is no real-time host: a 20 ms stall is an overrun here
                    "overrun_ms": 20.0},
            **({"tracking": {"folder": self.takes.folder}} if self.takes is not None else {}),
        }

    def step(self, now: float) -> list[Event]:
        """One plant step at rig time ``now`` [s]; returns a list of (kind, text) events
        (the takes' too: the plant put back at rest, a take written)."""
        events = self.devices.step(now)
        if self.takes is not None:
            events += self.takes.step(now)
        return events

    def status(self, now: float) -> str:
        """One line: rig time, drive state, current, flywheel speed, hops, distance."""
        return self.devices.status(now)

    def serve(self, should_stop: Callable[[], bool], on_event: Callable[[float, str, str], None] | None = None,
              on_status: Callable[[float, str], None] | None = None, status_every_s: float = 1.0) -> float:
        """Step the plant to the wall clock until ``should_stop()``; returns rig time [s].
        ``on_event(t, kind, text)`` gets each step's events, ``on_status(t, line)`` the
        status line every ``status_every_s`` [s]."""
        pacer = WallPacer(self.step_s, resync_behind_s=self.RESYNC_BEHIND_S)
        next_status = 0.0
        now = 0.0
        while not should_stop():
            now = pacer.wait()
            for kind, text in self.step(now):
                if on_event is not None:
                    on_event(now, kind, text)
            if on_status is not None and now >= next_status:
                next_status = now + status_every_s
                on_status(now, self.devices.status(now))
        return now

    def close(self) -> None:
        """Remove the port links, then close the rig's ptys (a take still recording written)."""
        self.links.close()
        if self.takes is not None:
            self.takes.close()
        self.devices.close()
