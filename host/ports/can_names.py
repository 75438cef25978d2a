"""The CAN interface names python-can accepts and each one's default channel, known
without importing python-can (it costs 0.15-0.2 s at start-up, which `robbit run
--check` and argument errors need not pay).

``PYTHON_CAN_BACKENDS`` is python-can 4.6's own table (``can.interfaces.BACKENDS``);
tests/test_can_names.py holds it against the installed library. A name outside it may
be a plugin (the ``can.interface`` entry points): only then is python-can asked.
"""

from __future__ import annotations

from firmware.config import short_repr

__all__ = ["CHANNEL_EXAMPLES", "DEFAULT_CHANNELS", "LAB_INTERFACES", "PYTHON_CAN_BACKENDS", "channel_needed",
           "check_interface", "default_channel", "valid_interfaces"]

LAB_INTERFACES = ("pcan", "socketcan", "kvaser", "slcan", "virtual")

PYTHON_CAN_BACKENDS = frozenset((
    "canalystii", "cantact", "etas", "gs_usb", "iscan", "ixxat", "kvaser", "neousys", "neovi", "nican", "nixnet",
    "pcan", "robotell", "seeedstudio", "serial", "slcan", "socketcan", "socketcand", "systec", "udp_multicast",
    "usb2can", "vector", "virtual"))

# python-can's own default channel of each interface that has one; the serial-port
# interfaces need the port named (an example of one for the message)
DEFAULT_CHANNELS: dict[str, str | int] = {"pcan": "PCAN_USBBUS1", "kvaser": 0, "socketcan": "can0", "virtual": "can0"}
CHANNEL_EXAMPLES = {"slcan": "/dev/ttyACM0", "serial": "/dev/ttyUSB0", "robotell": "/dev/ttyUSB0",
                    "seeedstudio": "/dev/ttyUSB0"}


def _installed_interfaces() -> frozenset[str]:
    """Every name the installed python-can accepts, plugins included (imports it)."""
    import can.interfaces

    return frozenset(can.interfaces.VALID_INTERFACES)


def valid_interfaces() -> tuple[str, ...]:
    """Every interface name python-can accepts (the lab's ones first)."""
    rest = sorted(_installed_interfaces() - set(LAB_INTERFACES))
    return LAB_INTERFACES + tuple(rest)


def check_interface(name: str, field: str = "can.interface =") -> str | None:
    """None if python-can knows ``name``; otherwise a message naming the valid ones
    (``field``: how the message names the setting, e.g. "--interface")."""
    if name in PYTHON_CAN_BACKENDS or name in _installed_interfaces():
        return None
    return "%s %s is not a python-can interface; valid: %s" % (field, short_repr(name), ", ".join(valid_interfaces()))


def default_channel(interface: str) -> str | int | None:
    """python-can's default channel of ``interface`` (PCAN_USBBUS1 for pcan, 0 for
    kvaser, can0 for socketcan), or None where it has none and one must be given."""
    return DEFAULT_CHANNELS.get(interface)


def channel_needed(interface: str, field: str = "can.channel") -> str:
    """The message for ``interface`` given without a channel where it has no default."""
    example = CHANNEL_EXAMPLES.get(interface)
    if example is not None:
        return ("%s is needed with interface %s: the adapter's serial port, e.g. %s (ls /dev/ttyACM* /dev/ttyUSB*)"
                % (field, interface, example))
    return ("%s is needed with interface %s: give the adapter's channel as python-can's %s interface names it"
            % (field, interface, interface))
