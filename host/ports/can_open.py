"""Opening the lab's USB-CAN adapter from the ``[can]`` section, with one clear line for
every way it can fail, and the can.log recorder that stamps every frame on one clock.

Adapters the lab uses, and what each needs:
  pcan       PEAK PCAN-USB: the PCAN-Basic library (libpcanbasic), channel PCAN_USBBUS1
  socketcan  any adapter with a Linux driver (PEAK, CANable candleLight, Kvaser with
             the kernel driver): the bitrate is set by the OS, ``ip link set can0 type
             can bitrate 1000000 && ip link set can0 up``; the configured bitrate is
             compared with the kernel's and a difference refused
  kvaser     Kvaser Leaf/USBcan: Kvaser's canlib (linuxcan), channel 0
  slcan      CANable-style LAWICEL adapters on a serial port, channel /dev/ttyACM0
  virtual    python-can's in-process bus (tests)
"""

from __future__ import annotations

import json
import shutil
import subprocess
import time
from collections.abc import Callable, Mapping
from typing import Any

import can
import can.interfaces

from host.ports.can_errors import INSTALL_HINTS, CanOpenError, open_error, quiet_python_can
from host.ports.can_names import channel_needed, check_interface, default_channel, valid_interfaces

__all__ = ["CanOpenError", "INSTALL_HINTS", "StampedRecorder", "channel_needed", "check_interface",
           "default_channel", "open_bus", "socketcan_bitrate", "valid_interfaces"]

def socketcan_bitrate(channel: str,
                      run: Callable[..., subprocess.CompletedProcess[Any]] = subprocess.run) -> int | None:
    """The bitrate [bit/s] the kernel has set for ``channel``, or None when it has none
    (vcan) or ``ip`` is not there; CanOpenError when the interface does not exist."""
    if shutil.which("ip") is None:
        return None
    r = run(["ip", "-details", "-json", "link", "show", channel], capture_output=True, text=True, timeout=5)
    if r.returncode != 0:
        raise CanOpenError("CAN interface %s does not exist (%s); %s" % (
            channel, r.stderr.strip() or "ip link show failed",
            INSTALL_HINTS["socketcan"].replace("CHANNEL", channel).replace("BITRATE", "1000000")))
    try:
        info = json.loads(r.stdout)[0]
    except (ValueError, IndexError):
        return None
    return info.get("linkinfo", {}).get("info_data", {}).get("bittiming", {}).get("bitrate")


def open_bus(section: Mapping[str, Any],
             bitrate_of: Callable[[str], int | None] = socketcan_bitrate) -> can.BusABC:
    """A python-can bus for the ``[can]`` section (interface, channel, bitrate [bit/s],
    options): the one place every command opens a CAN adapter. Every way python-can
    fails becomes one CanOpenError line naming the cause and the fix
    (host.ports.can_errors), python-can's import-time warnings silenced."""
    quiet_python_can()
    interface, channel, bitrate = section["interface"], section["channel"], section["bitrate"]
    kwargs = dict(section.get("options", {}))
    if interface == "slcan":
        kwargs.setdefault("sleep_after_open", 0)
    if interface == "socketcan":
        kernel = bitrate_of(channel)
        if kernel is not None and kernel != bitrate:
            raise CanOpenError("can.bitrate = %d bit/s but %s runs at %d bit/s; set one to the other "
                               "(sudo ip link set %s down; sudo ip link set %s type can bitrate %d; "
                               "sudo ip link set %s up)" % (bitrate, channel, kernel, channel, channel, bitrate,
                                                           channel))
    try:
        return can.Bus(interface=interface, channel=channel, bitrate=bitrate, **kwargs)
    except Exception as e:  # the hardware boundary: every way it fails becomes one line
        raise open_error(e, interface, channel, bitrate) from None


class StampedRecorder(can.Listener):
    """Forwards frames to a can.log writer with one clock and the real channel name.

    Interfaces stamp received frames on their own clocks (hardware counters, the
    kernel's wall time); here every frame, sent or received, gets ``time.monotonic()``
    when this PC handled it -- the clock of the run's ``t0_monotonic_s`` -- and the
    configured channel instead of python-can's placeholder."""

    def __init__(self, writer: can.Listener, channel: str, clock: Callable[[], float] = time.monotonic) -> None:
        self.writer = writer
        self.channel = channel
        self.clock = clock

    def on_message_received(self, msg: can.Message) -> None:
        msg.timestamp = self.clock()
        msg.channel = self.channel
        self.writer(msg)

    def stop(self) -> None:
        self.writer.stop()
