"""Is the configured CAN adapter there, and is it one? Asked before any other device is
touched (``probe_adapter``).

A stale lab file (the rig stopped, its ptys gone or reused) names serial devices that
may now be other people's terminals. So, for a serial adapter (slcan):
1. the path must exist;
2. it must not be anybody's controlling terminal (a shell's pty, a console): found in
   /proc without writing a byte to it;
3. only then the LAWICEL version query ``V\\r`` is sent, and the port must answer
   ``Vhhhh\\r`` within PROBE_TIMEOUT_S.
Each refusal is one AdapterAbsentError line. The other interfaces: socketcan's channel
must be a network interface (/sys/class/net); python-can's serial-port interfaces get
checks 1 and 2; the rest are asked what python-can detects, and a channel it does not
list among those it found is refused (a scan that finds none, or takes seconds, is left
to python-can's own open, which names what is missing). Virtual buses: nothing.

The brake port gets checks 1 and 2 too (``check_serial_port``), before it is opened.
"""

from __future__ import annotations

import os
import re
import select
import stat
import time

from host.ports.can_errors import CanOpenError, quiet_python_can

# a LAWICEL adapter answers at once (the emulated one within a plant step, 1 ms); a
# USB CDC adapter within a few USB frames
PROBE_TIMEOUT_S = 0.5
_VERSION = re.compile(rb"V[0-9A-Fa-f]{4}\r")


class AdapterAbsentError(CanOpenError):
    """No CAN adapter answers on the configured port (the message is the one line)."""


class BrakePortAbsentError(AdapterAbsentError):
    """The brake port is missing or is somebody's terminal (the message is the one
    line). An AdapterAbsentError so that callers refuse it with its line alone."""


# python-can interfaces whose channel is a serial port path (slcan also gets the query)
SERIAL_INTERFACES = ("slcan", "serial", "robotell", "seeedstudio")
# channels that are not devices (virtual) or whose scan is not worth its time
# (socketcand listens 4 s for beacons; udp_multicast's are addresses, not devices)
UNPROBED_INTERFACES = ("virtual", "socketcand", "udp_multicast")


def absent_line(channel: str, why: str = "", lead: str = "no CAN adapter answers on",
                device: str = "adapter") -> str:
    """The one line for ``channel`` [a path or name] where no ``device`` answers."""
    hint = ("is the rig running? robbit rig" if _looks_like_rig(channel)
            else "is the %s plugged in? ls /dev/ttyACM* /dev/ttyUSB*" % device)
    return "%s %s%s: %s" % (lead, channel, " (%s)" % why if why else "", hint)


def _looks_like_rig(channel: str) -> bool:
    """A pseudo-terminal or a link in a run-time folder: what the rehearsal rig writes."""
    return channel.startswith("/dev/pts/") or "/robbit" in channel


def terminal_users(path: str, proc: str = "/proc") -> list[tuple[int, str]]:
    """(pid, command) of every process whose controlling terminal is the tty ``path``
    (a shell in a terminal window, a login): that port is someone's terminal, not an
    adapter. Reads /proc only; [] where /proc is not there."""
    try:
        rdev = os.stat(path).st_rdev
    except OSError:
        return []
    users = []
    try:
        pids = [p for p in os.listdir(proc) if p.isdigit()]
    except OSError:
        return []
    for pid in pids:
        try:
            with open(os.path.join(proc, pid, "stat"), "rb") as f:
                text = f.read()
        except OSError:
            continue  # gone meanwhile
        head, _, rest = text.rpartition(b")")
        fields = rest.split()
        if len(fields) > 4 and _same_device(int(fields[4]), rdev):
            users.append((int(pid), head.split(b"(", 1)[-1].decode(errors="replace")))
    return users


def _same_device(tty_nr: int, rdev: int) -> bool:
    """/proc's tty_nr (the kernel's encoding of major and minor) is the device ``rdev``."""
    if tty_nr == 0:
        return False  # no controlling terminal
    major, minor = (tty_nr >> 8) & 0xFFF, (tty_nr & 0xFF) | ((tty_nr >> 12) & 0xFFF00)
    return (major, minor) == (os.major(rdev), os.minor(rdev))


def probe_adapter(section: dict, timeout_s: float = PROBE_TIMEOUT_S) -> str | None:
    """Ask the ``[can]`` section's adapter who it is: its version answer (slcan, e.g.
    "V1013"), or None where the interface has no such question (the checks above
    passed, or it is not probed). Raises AdapterAbsentError (one line) when the port
    is missing, is somebody's terminal, does not answer, or is not among the channels
    python-can finds."""
    interface = section["interface"]
    channel = str(section["channel"])
    if interface in SERIAL_INTERFACES:
        if "://" in channel:
            return None  # a pyserial URL (socket://, loop://): no device file to check
        channel = channel.split("@")[0]  # python-can's "port@baud" form
        _check_path(channel, AdapterAbsentError, "no CAN adapter answers on")
        return _ask_version(channel, timeout_s) if interface == "slcan" else None
    if interface == "socketcan":
        if not os.path.exists(os.path.join("/sys/class/net", channel)):
            raise AdapterAbsentError(absent_line(channel, "no such network interface; ip link show"))
        return None
    if interface not in UNPROBED_INTERFACES:
        _check_detected(interface, channel)
    return None


def check_serial_port(port: str) -> None:
    """Refuse the brake ``port`` [a device path] before a byte is written to it: it
    must exist, be a character device and be nobody's controlling terminal; raises
    BrakePortAbsentError (one line). A pyserial URL (loop://, socket://) is left to
    its open."""
    if "://" not in port:
        _check_path(port, BrakePortAbsentError, "no brake board on", "brake board")


def _check_path(path: str, error: type[AdapterAbsentError], lead: str, device: str = "adapter") -> None:
    """The serial port ``path`` exists, is a character device and is nobody's terminal."""
    why = None
    if not os.path.exists(path):
        why = "no such device"
    elif not stat.S_ISCHR(os.stat(path).st_mode):
        why = "not a serial device"
    else:
        users = terminal_users(path)
        if users:
            why = "it is a terminal, of %s pid %d; nothing was written to it" % (users[0][1], users[0][0])
    if why:
        raise error(absent_line(path, why, lead, device))


def _check_detected(interface: str, channel: str) -> None:
    """Refuse ``channel`` when python-can's scan of ``interface`` finds channels and it
    is not one of them. A scan that finds none is no proof (the interface may not scan,
    or its library is missing): python-can's open then says what is wrong."""
    import can

    quiet_python_can()  # the scan imports the interface module, which logs on import
    found = [str(c.get("channel")) for c in can.detect_available_configs(interfaces=[interface])]
    if found and channel not in found:
        raise AdapterAbsentError(absent_line(channel, "python-can's %s finds only %s" % (interface, ", ".join(found))))


def _ask_version(channel: str, timeout_s: float) -> str:
    """Send ``V\\r`` and wait for ``Vhhhh\\r`` (other lines, e.g. frames of a channel
    left open, are skipped)."""
    try:
        fd = os.open(channel, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    except OSError as e:
        raise AdapterAbsentError(absent_line(channel, e.strerror or str(e))) from None
    try:
        _raw(fd)
        os.write(fd, b"V\r")
        got = b""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            ready, _, _ = select.select([fd], [], [], max(0.0, deadline - time.monotonic()))
            if not ready:
                break
            try:
                chunk = os.read(fd, 256)
            except BlockingIOError:
                continue
            except OSError as e:  # the other side went away
                raise AdapterAbsentError(absent_line(channel, e.strerror or str(e))) from None
            if not chunk:
                break
            got += chunk
            m = _VERSION.search(got)
            if m:
                return m.group(0)[:-1].decode()
        raise AdapterAbsentError(absent_line(channel, "no answer to the version query within %.1f s" % timeout_s))
    finally:
        os.close(fd)


def _raw(fd: int) -> None:
    """A tty that carries bytes (no echo, no line editing), as pyserial sets it."""
    import termios
    import tty

    try:
        tty.setraw(fd)
    except termios.error:  # not a tty (a FIFO, a socket's device): bytes as they are
        pass
