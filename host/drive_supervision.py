"""Ending the EPOS2's supervision of this PC in order.

Commissioning arms the drive's heartbeat consumer (0x1016:01 = master node << 16 |
timeout ms, with the reaction 0x6007): from the PC's first heartbeat on, the drive
faults (EMCY 0x8130, an entry in its error history 0x1003) whenever that heartbeat
stops. That is what a dead PC, a SIGKILL or a pulled cable must do; an orderly end must
not, or every run leaves the drive faulted and people learn to ignore drive faults.

So an orderly end, after the safe state, writes 0x1016:01 = 0 (CiA 301: an entry whose
heartbeat time is 0 is not used) while the PC's heartbeat still goes out, and only then
lets the heartbeat stop. The next commissioning arms it again.
"""

from __future__ import annotations

import sys
import time
from typing import TYPE_CHECKING, Callable

from firmware.epos2 import sdo
from firmware.ticks import ticks_diff

if TYPE_CHECKING:
    from firmware.epos2.client import Epos2Client
    from firmware.measurement import Measurement
    from host.ports.serial_port import MicrosecondClock
    from host.recording import RunRecorder

CONSUMER_INDEX = 0x1016
CONSUMER_SUB = 1  # the entry commissioning writes (firmware/epos2/startup.py)
# the safe frames (zero current, disable controlword, SYNC, our heartbeat) go out at
# most this often while the drive's answer is awaited [us]
SAFE_FRAME_EVERY_US = 1000


def supervision_check(drive_cfg: dict, allow_unsupervised: bool, rec: RunRecorder) -> tuple[str, bool, str]:
    """The pre-flight row (name, passed, detail): is the drive told to watch this PC's
    heartbeat ([drive] ``drive_cfg``), or the override given (``allow_unsupervised``:
    then said on stderr and recorded in ``rec``, a host.recording.RunRecorder)?"""
    d = drive_cfg
    if d["master_heartbeat_ms"] > 0:
        return ("drive-side supervision", True, "the drive consumes this PC's heartbeat every %d ms, "
                "timeout %d ms, reaction 0x6007 = %d" % (d["master_heartbeat_ms"], d["master_heartbeat_timeout_ms"],
                                                          d["abort_connection_option"]))
    if allow_unsupervised:
        warning = ("WARNING: drive-side supervision OFF by explicit override (drive.master_heartbeat_ms = 0): "
                   "if this PC dies the drive keeps its last current")
        sys.stderr.write(warning + "\n")
        rec.event(0.0, "unsupervised_override", warning=warning)
        return ("drive-side supervision", True, "OVERRIDDEN: " + warning)
    return ("drive-side supervision", False, "drive.master_heartbeat_ms = 0: the drive would not notice "
            "a dead PC; set it > 0 (default 10) or pass --allow-unsupervised-drive")


def disarm_consumer(client: Epos2Client, clock: MicrosecondClock, meas: Measurement,
                    poll: Callable[[int], None] | None = None) -> str | None:
    """Switch the drive's consumer of our heartbeat off (0x1016:01 = 0) by one blocking
    SDO download through the ``firmware.epos2.client.Epos2Client`` ``client``, its safe
    frames (and with them our heartbeat) sent every SAFE_FRAME_EVERY_US meanwhile, so
    the consumer keeps hearing us until the drive has confirmed the write. ``poll(now_us)``
    runs while the answer is awaited (the brake link's service). Takes at most the
    client's SDO timeout. Returns None when the drive confirmed, else what failed (the
    drive then trips its heartbeat fault by itself, as for a dead PC)."""
    now = clock.ticks_us()
    client.safe(now)
    last = now
    if client.sdo.download(now, CONSUMER_INDEX, CONSUMER_SUB, 0, 4) != 0:
        return client.sdo.describe()
    st = sdo.BUSY
    while st == sdo.BUSY:
        now = clock.ticks_us()
        client.read(now, meas)  # the SDO answer arrives through the client's port
        st = client.sdo.poll(now)
        if ticks_diff(now, last) >= SAFE_FRAME_EVERY_US:
            client.safe(now)
            last = now
        if st == sdo.BUSY:
            if poll is not None:
                poll(now)
            time.sleep(0.0002)
    return None if st == sdo.DONE else client.sdo.describe()
