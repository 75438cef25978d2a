"""python-can's ways of failing to open an adapter, each turned into one line naming the
cause and the fix (``open_error``), and python-can's import-time log noise silenced
(``quiet_python_can``).

python-can reports a missing vendor library differently on each interface: pcan raises
``OSError('pcanbasic library not found.')``, kvaser logs "Kvaser canlib is unavailable."
on import and then fails with ``NameError: name 'canGetNumberOfChannels' is not
defined``, others raise ImportError or CanInterfaceNotImplementedError. A missing device
shows as an OSError errno (socketcan) or as pyserial's "[Errno N] could not open port"
text inside a CanInitializationError (slcan). Here each becomes the cause in words and
the fix: the library to install and where from, the command to run, the group to join.
"""

from __future__ import annotations

import errno
import logging
import os
import re

import can

# the vendor library each interface loads, named when it is missing
VENDOR_LIBRARIES = {
    "pcan": "PEAK's PCAN-Basic library (libpcanbasic.so; PCANBasic.dll on Windows)",
    "kvaser": "Kvaser's canlib (libcanlib.so; canlib32.dll on Windows)",
}
SOCKETCAN_FIX = ("use the kernel driver instead: interface socketcan, channel can0 (sudo ip link set can0 type can "
                 "bitrate 1000000 && sudo ip link set can0 up)")
INSTALL_HINTS = {
    "pcan": "install the 'PCAN-Basic API for Linux' from peak-system.com (Windows: the PCAN driver package), or "
            + SOCKETCAN_FIX,
    "kvaser": "install 'Kvaser Linux Drivers and SDK' (linuxcan) from kvaser.com (Windows: Kvaser's CANlib SDK), "
              "or " + SOCKETCAN_FIX,
    "socketcan": "socketcan needs Linux and a configured interface: "
                 "sudo ip link set CHANNEL type can bitrate BITRATE && sudo ip link set CHANNEL up",
    "slcan": "check the adapter's serial port (ls /dev/ttyACM* /dev/ttyUSB*) and that you may open it "
             "(group dialout)",
}
# what to check when the library is there but the adapter does not open
DEVICE_HINTS = {
    "pcan": "is the PCAN-USB plugged in (lsusb lists PEAK), the channel one of PCAN_USBBUS1, PCAN_USBBUS2, ... and "
            "no other program (PCAN-View) holding it?",
    "kvaser": "is the Kvaser plugged in and the channel its number (0 for the first)? listChannels, from "
              "linuxcan, lists them",
}
# socketcan and the serial-port interfaces: the errno says which fix applies
_NO_INTERFACE = "ip link show lists the CAN interfaces there are; is the adapter plugged in?"
_NO_ACCESS = "join the group that owns it: sudo usermod -aG dialout $USER, then log in again"
ERRNO_HINTS = {
    errno.ENODEV: _NO_INTERFACE,
    errno.ENXIO: _NO_INTERFACE,
    errno.EAFNOSUPPORT: "this kernel has no SocketCAN (a container, WSL or not Linux): sudo modprobe can_raw, "
                        "or use the adapter's own library (interface pcan or kvaser)",
    errno.ENETDOWN: "bring it up: sudo ip link set CHANNEL type can bitrate BITRATE && sudo ip link set CHANNEL up",
    errno.ENOENT: "is the adapter plugged in? ls /dev/ttyACM* /dev/ttyUSB*",
    errno.EACCES: _NO_ACCESS,
    errno.EPERM: _NO_ACCESS,
    errno.EBUSY: "another program holds it: fuser CHANNEL names it; close that program",
}
# python-can's messages logged on import that open_error says better, or that do not
# apply here: can.log restamps every frame on this PC's monotonic clock
# (StampedRecorder), so pcan's boot-relative timestamps without the uptime package
# change nothing
_QUIET = {
    "can.pcan": "uptime library not available",
    "can.kvaser": "Kvaser canlib is unavailable",
}


class CanOpenError(RuntimeError):
    """The adapter could not be opened; the message names the cause and the fix."""


class _DropMessage(logging.Filter):
    """Drops the records of one logger whose message starts with ``prefix``."""

    def __init__(self, prefix: str) -> None:
        super().__init__()
        self.prefix = prefix

    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.msg).startswith(self.prefix)


def quiet_python_can() -> None:
    """Silence the python-can import-time warnings in ``_QUIET``, and only those: a
    filter on each logger, installed once, before the interface module is imported
    (they are logged as it loads)."""
    for name, prefix in _QUIET.items():
        logger = logging.getLogger(name)
        if not any(isinstance(f, _DropMessage) and f.prefix == prefix for f in logger.filters):
            logger.addFilter(_DropMessage(prefix))


def open_error(e: BaseException, interface: str, channel: object, bitrate: int) -> CanOpenError:
    """One line for python-can's failure ``e`` to open ``interface`` ``channel`` at
    ``bitrate`` [bit/s]: what is wrong, then the fix (the caller raises it)."""
    if _library_missing(e, interface):
        library = VENDOR_LIBRARIES.get(interface)
        cause = ("%s is not installed" % library if library
                 else "python-can's %s interface cannot load its driver (%s)" % (interface, _one_line(e)))
        hint = INSTALL_HINTS.get(interface, "install the driver python-can's %s interface needs" % interface)
        text = "CAN interface %s cannot be used here: %s; %s" % (interface, cause, hint)
    else:
        code = _errno_of(e)
        cause = os.strerror(code) if code is not None and code in ERRNO_HINTS else _one_line(e)
        text = "cannot open CAN %s channel %s: %s; %s" % (interface, channel, cause, _device_hint(code, interface))
    return CanOpenError(text.replace("CHANNEL", str(channel)).replace("BITRATE", str(bitrate)))


def _library_missing(e: BaseException, interface: str) -> bool:
    """Whether ``e`` says the interface's library (not the adapter) is missing."""
    if isinstance(e, (ImportError, can.CanInterfaceNotImplementedError)):
        return True
    if isinstance(e, NameError):  # kvaser: canlib's functions were never bound
        return True
    text = str(e).lower()
    return "library" in text and ("not found" in text or "could not be loaded" in text or "unavailable" in text)


def _device_hint(code: int | None, interface: str) -> str:
    """The fix for an adapter that did not open: by its errno ``code`` where there is
    one, else what to check on this interface."""
    if code is not None and code in ERRNO_HINTS:
        return ERRNO_HINTS[code]
    if interface in DEVICE_HINTS:
        return DEVICE_HINTS[interface]
    return INSTALL_HINTS.get(interface, "check the channel and the adapter's connection")


def _errno_of(e: BaseException | None) -> int | None:
    """The errno of ``e`` or of what it wraps (pyserial's '[Errno 13] could not open
    port' text inside python-can's CanInitializationError), or None."""
    for err in (e, getattr(e, "__cause__", None), getattr(e, "__context__", None)):
        if isinstance(err, OSError) and err.errno is not None:
            return err.errno
        m = re.search(r"\[Errno (\d+)\]", str(err)) if err is not None else None
        if m:
            return int(m.group(1))
    return None


def _one_line(e: BaseException) -> str:
    """python-can's message on one line, at most 300 characters."""
    text = " ".join(str(e).split()) or type(e).__name__
    return text[:300]
