"""``robbit epos2 scan|info|faults|clear-faults|write-motor|configure-pdo|store``:
commissioning a Maxon EPOS2 with the canopen library's RemoteNode and our EDS.

Works on a factory drive and on one set up with EPOS Studio: ``info`` reads only
objects the EPOS2 has (versions from 0x2003, not 0x1009/0x100A) and shows an object a
drive lacks as absent. The bus comes from ``--config LAB.toml`` ([can] interface,
channel, bitrate, node_id) or the options, which win over the file; options may come
before or after the action. A refused write names the object, the value and the
drive's abort code, and what was written before it.

The functions below the parsers take a connected ``canopen.RemoteNode`` and can be
used from scripts and tests.

Long module: the seven actions, the bus they share and the RemoteNode functions they
call, so that a script needs this one import; each action ends with its next step.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any

import canopen
from canopen.sdo import SdoAbortedError, SdoCommunicationError

from firmware.epos2 import cia402, pdo
from firmware.epos2.emcy import fault_name
from firmware.epos2.sdo import abort_name
from host.drive_setup import DRIVE_SETUP
from robbit.commands.args import add_renamed, bounded_float, bounded_int

BITRATES = (10000, 20000, 50000, 100000, 125000, 250000, 500000, 800000, 1000000)
# bus settings: text, numbers and the EDS path (None: the bundled one)
# (channel None: python-can's default for the interface, host.ports.can_open.default_channel)
DEFAULTS: dict[str, Any] = {"interface": "socketcan", "channel": None, "bitrate": 1000000, "node_id": 1, "eds": None,
                             "sdo_timeout": 0.5}


class DriveError(RuntimeError):
    """A refused or unanswered request, with the object and value named."""


def _eds_path():
    import firmware.epos2

    return os.path.join(os.path.dirname(firmware.epos2.__file__), "epos2.eds")


def _bitrate(text):
    v = bounded_int("--bitrate", 10000, 1000000, "bit/s")(text)
    if v not in BITRATES:
        raise argparse.ArgumentTypeError("--bitrate %d bit/s is not a CAN bitrate; use one of %s"
                                         % (v, ", ".join(map(str, BITRATES))))
    return v


def _option(key):
    """write-motor's option for a DRIVE_SETUP option key: continuous_mA -> --continuous-mA."""
    return "--" + key.replace("_", "-").replace("-ma", "-mA")


def _common():
    c = argparse.ArgumentParser(add_help=False)
    S = argparse.SUPPRESS  # absent unless given: a later action's parser must not overwrite it
    c.add_argument("--config", default=S, metavar="LAB.toml", help="lab configuration: [can] interface, channel, "
                   "bitrate, node_id (the options below win)")
    c.add_argument("--interface", default=S, help="python-can interface (socketcan, pcan, kvaser, slcan, virtual, ...)")
    c.add_argument("--channel", default=S, help="python-can channel (can0, PCAN_USBBUS1, /dev/ttyACM0, ...)")
    c.add_argument("--bitrate", type=_bitrate, default=S, metavar="BIT/S", help="bit/s (default 1000000)")
    c.add_argument("--node-id", type=bounded_int("--node-id", 1, 127), default=S, help="EPOS2 node id 1..127 (default 1)")
    c.add_argument("--eds", default=S, help="EDS file (default firmware/epos2/epos2.eds)")
    add_renamed(c, "--sdo-timeout-s", "--sdo-timeout", dest="sdo_timeout", type=bounded_float("--sdo-timeout-s", 0.001,
                10.0, "s"), default=S, metavar="S", help="SDO response timeout in s (default 0.5)")
    return c


def add_parsers(sub: argparse._SubParsersAction) -> None:
    common = _common()
    p = sub.add_parser("epos2", parents=[common], help="Maxon EPOS2 over CANopen: scan, inspect, configure, store")
    es = p.add_subparsers(dest="epos2_action", metavar="ACTION")
    s = es.add_parser("scan", parents=[common], help="list the node ids that answer on the bus")
    add_renamed(s, "--wait-s", "--wait", dest="wait", type=bounded_float("--wait-s", 0.01, 60.0, "s"), default=0.5,
                metavar="S", help="time to collect answers in s (0.01..60)")
    s.set_defaults(func=_cmd_scan)
    es.add_parser("info", parents=[common], help="identity, versions (0x2003), state, motor and sensor data").set_defaults(
        func=_cmd_info)
    es.add_parser("faults", parents=[common], help="error register and error history (0x1001, 0x1003)").set_defaults(
        func=_cmd_faults)
    es.add_parser("clear-faults", parents=[common], help="fault reset (rising edge of 0x6040 bit 7) and clear 0x1003"
                  ).set_defaults(func=_cmd_clear_faults)
    w = es.add_parser("write-motor", parents=[common], help="motor data 0x6402, 0x6410 and sensor 0x2210")
    for o in DRIVE_SETUP:
        opt = _option(o.option)
        w.add_argument(opt, dest=o.option, type=bounded_int(opt, o.lo, o.hi),
                       help="0x%04X:%02X %s%s" % (o.index, o.sub, o.what, (" (%s)" % o.unit) if o.unit else ""))
    w.set_defaults(func=_cmd_write_motor)
    c = es.add_parser("configure-pdo", parents=[common],
                      help="RPDO1 [6040,2030] type 255, TPDO1 [6041,606C|2028] and TPDO2 [6064,6078] type 1, others off")
    c.add_argument("--velocity", choices=("actual", "averaged"), default="actual", help="0x606C or 0x2028 in TPDO1")
    c.set_defaults(func=_cmd_configure_pdo)
    es.add_parser("store", parents=[common], help="save all parameters to the drive's flash (0x1010:1 = 'save')"
                  ).set_defaults(func=_cmd_store)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


# -- library functions on a connected RemoteNode -------------------------------------
def scan(network: canopen.Network, wait_s: float = 0.5) -> list[int]:
    """Node ids that answer an SDO probe of 0x1000 within ``wait_s``."""
    network.scanner.reset()
    network.scanner.search()
    time.sleep(wait_s)
    return sorted(network.scanner.nodes)


def _read(node, index, sub=None, optional=False):
    try:
        var = node.sdo[index] if sub is None else node.sdo[index][sub]
        return var.raw
    except SdoAbortedError as e:
        if optional and e.code in (0x06020000, 0x06090011):
            return None
        raise DriveError("reading 0x%04X:%02X: SDO abort %s (0x%08X)" % (index, sub or 0, abort_name(e.code), e.code))


INFO = (
    ("device_type", 0x1000, None), ("name", 0x1008, None),
    ("vendor_id", 0x1018, 1), ("product_code", 0x1018, 2), ("revision", 0x1018, 3), ("serial", 0x1018, 4),
    ("software_version", 0x2003, 1), ("hardware_version", 0x2003, 2),
    ("application_number", 0x2003, 3), ("application_version", 0x2003, 4),
    ("heartbeat_ms", 0x1017, None), ("heartbeat_consumer_1", 0x1016, 1), ("heartbeat_consumer_2", 0x1016, 2),
    ("abort_connection", 0x6007, None),
    ("motor_type", 0x6402, None), ("continuous_mA", 0x6410, 1), ("output_mA", 0x6410, 2), ("pole_pairs", 0x6410, 3),
    ("max_rpm", 0x6410, 4), ("thermal_ds", 0x6410, 5), ("encoder_pulses", 0x2210, 1), ("sensor_type", 0x2210, 2),
)
# what each info number is, after it (as the lab file's comments say it)
ABORT_OPTIONS = {0: "no action", 1: "fault", 2: "disable voltage", 3: "quick stop"}
MODES = {-6: "", -5: "", -3: "current mode", -2: "velocity mode", -1: "position mode", 1: "profile position",
         3: "profile velocity", 6: "homing", 7: "interpolated position", 0: "none"}


def _consumer(v):
    return "watches node %d, timeout %d ms%s" % ((v >> 16) & 0xFF, v & 0xFFFF, "" if v & 0xFFFF else " (off)")


INFO_TEXT = {
    "device_type": lambda v: "0x1000 (CiA %d device profile)" % (v & 0xFFFF),
    "heartbeat_ms": lambda v: "ms, 0x1017 heartbeat period%s" % (" (0 = off)" if not v else ""),
    "heartbeat_consumer_1": lambda v: "0x1016:01, " + _consumer(v),
    "heartbeat_consumer_2": lambda v: "0x1016:02, " + _consumer(v),
    "abort_connection": lambda v: "0x6007, on heartbeat loss: %s" % ABORT_OPTIONS.get(v, "?"),
    "statusword": lambda v: "(0x6041; its CiA 402 state on the next line)",
    "mode_display": lambda v: "0x6061 (%s)" % (MODES.get(v) or "mode %d" % v),
}
for _o in DRIVE_SETUP:
    INFO_TEXT[_o.option] = (lambda o: lambda v: "%s0x%04X:%02X %s" % (
        (o.unit + ", ") if o.unit else "", o.index, o.sub, o.what))(_o)
INFO_TEXT["thermal_ds"] = lambda v: "x 0.1 s = %.1f s, 0x6410:05 winding thermal time constant" % (v / 10.0)
HEX32 = ("device_type", "vendor_id", "product_code", "revision", "heartbeat_consumer_1", "heartbeat_consumer_2")
HEX16 = ("software_version", "hardware_version", "statusword")


def read_info(node: canopen.RemoteNode) -> dict:
    """Identity, versions (0x2003), heartbeat, statusword/state, mode display, motor and
    sensor data; None for an object this drive does not have."""
    info = {}
    for key, index, sub in INFO:
        info[key] = _read(node, index, sub, optional=key not in ("device_type", "vendor_id"))
    sw = _read(node, 0x6041)
    info["statusword"] = sw
    info["state"] = cia402.state_name(cia402.state_of(sw))
    info["mode_display"] = _read(node, 0x6061)
    return info


def read_faults(node: canopen.RemoteNode) -> tuple[int, list[int]]:
    """(error register, [newest first EMCY codes from 0x1003])."""
    register = _read(node, 0x1001)
    count = _read(node, 0x1003, 0)
    codes = [_read(node, 0x1003, i) for i in range(1, min(count, 5) + 1)]
    return register, codes


def clear_faults(node: canopen.RemoteNode) -> int:
    """Fault reset on a rising edge of bit 7, then clear the error history."""
    node.sdo[0x6040].raw = cia402.CW_DISABLE_VOLTAGE
    node.sdo[0x6040].raw = cia402.CW_FAULT_RESET
    node.sdo[0x6040].raw = cia402.CW_DISABLE_VOLTAGE
    node.sdo[0x1003][0].raw = 0
    return node.sdo[0x6041].raw


def write_motor(node: canopen.RemoteNode, **values: int | None) -> list[str]:
    """Write the given motor/sensor entries (option keys of host.drive_setup.DRIVE_SETUP;
    None = leave), in table order. A refusal raises DriveError naming the object, the
    value, the abort and what was written before it; the drive is disabled first
    (0x6040 = 0)."""
    node.sdo[0x6040].raw = cia402.CW_DISABLE_VOLTAGE  # the drive refuses motor data with the stage enabled
    done: list[str] = []
    for o in DRIVE_SETUP:
        value = values.get(o.option)
        if value is None:
            continue
        try:
            var = node.sdo[o.index] if o.sub == 0 and o.index == 0x6402 else node.sdo[o.index][o.sub]
            var.raw = value
        except SdoAbortedError as e:
            raise DriveError("0x%04X:%02X (%s) = %d refused: %s (0x%08X); written before it: %s"
                             % (o.index, o.sub, o.what, value, abort_name(e.code), e.code,
                                ", ".join(done) if done else "nothing")) from None
        done.append("0x%04X:%02X = %d" % (o.index, o.sub, value))
    return done


def configure_pdo(node: canopen.RemoteNode, velocity_index: int = pdo.VELOCITY_ACTUAL) -> tuple:
    """Install the firmware's PDO layout (``firmware.epos2.pdo.mapping_script``, the
    same SDO writes the client makes at start-up), then read it back with canopen's
    PDO API. The node is put in PRE-OPERATIONAL first: the EPOS2 refuses PDO changes
    when operational (0x0F00FFC0)."""
    node.nmt.state = "PRE-OPERATIONAL"
    time.sleep(0.01)
    for index, sub, value, size in pdo.mapping_script(node.id, velocity_index):
        try:
            node.sdo.download(index, sub, value.to_bytes(size, "little"))
        except SdoAbortedError as e:
            raise DriveError("0x%04X:%02X = 0x%X refused: %s (0x%08X); the PDOs are left as they are now "
                             "(run configure-pdo again)" % (index, sub, value, abort_name(e.code), e.code)) from None
    node.rpdo.read()
    node.tpdo.read()
    return node.rpdo, node.tpdo


def enable_current_mode(node: canopen.RemoteNode, timeout_s: float = 1.0) -> int:
    """Mode -3 and the CiA 402 sequence to Operation Enabled (fault reset included).

    canopen's BaseNode402 has no name for mode -3, so this writes 0x6060 raw.
    Returns the final statusword; raises TimeoutError if the drive never gets there.
    """
    node.sdo[0x6060].raw = cia402.MODE_CURRENT
    last_cw = cia402.CW_DISABLE_VOLTAGE
    deadline = time.monotonic() + timeout_s
    while True:
        sw = node.sdo[0x6041].raw
        state = cia402.state_of(sw)
        if state == cia402.OPERATION_ENABLED:
            return sw
        if time.monotonic() > deadline:
            raise TimeoutError("drive stuck in %s (statusword 0x%04X)" % (cia402.state_name(state), sw))
        last_cw = cia402.next_controlword(state, last_cw)
        node.sdo[0x6040].raw = last_cw


def store(node: canopen.RemoteNode) -> None:
    """Save all parameters (0x1010:1 = 'save' as UINT32 0x65766173)."""
    node.sdo[0x1010][1].raw = 0x65766173


# -- command wrappers ----------------------------------------------------------------
def settings(args: argparse.Namespace) -> dict[str, Any]:
    """Bus settings: defaults < lab file [can] (``--config``) < options given."""
    out = dict(DEFAULTS)
    path = getattr(args, "config", None)
    if path is not None:
        from firmware.config import ConfigError
        from host.lab_config import load_lab_config

        try:
            lab = load_lab_config(path)
        except ConfigError as e:
            raise DriveError("--config: %s" % e) from None
        except (OSError, UnicodeDecodeError, ValueError, RecursionError) as e:
            raise DriveError("--config %s cannot be read: %s" % (path, e)) from None
        out.update({k: lab.can[k] for k in ("interface", "channel", "bitrate", "node_id")})
    for key in DEFAULTS:
        if hasattr(args, key):
            out[key] = getattr(args, key)
    out["channel"] = _channel(out["interface"], out["channel"])
    if out["eds"] is not None and not os.path.isfile(out["eds"]):
        raise DriveError("--eds %s is not a file (leave it out for firmware/epos2/epos2.eds)" % out["eds"])
    return out


def _channel(interface: str, channel: str | int | None) -> str | int:
    """The channel to open: the one given, else python-can's default for
    ``interface``; DriveError for an unknown interface or one that needs a channel."""
    from host.ports.can_names import channel_needed, check_interface, default_channel

    bad = check_interface(interface, "--interface")
    if bad:
        raise DriveError(bad)
    if channel is None:
        channel = default_channel(interface)
    if channel is None:
        raise DriveError(channel_needed(interface, "--channel"))
    return channel


def _open(s: dict[str, Any]) -> tuple[canopen.Network, canopen.RemoteNode]:
    """The network on the adapter of the bus settings ``s`` and the drive's node.
    The bus is opened as ``robbit run`` opens it (host.ports: the adapter probed
    first, then opened): CanOpenError, one line, when it is not there; DriveError when
    the EDS cannot be loaded."""
    from host.ports.adapter_probe import probe_adapter
    from host.ports.can_open import open_bus

    section = {"interface": s["interface"], "channel": s["channel"], "bitrate": s["bitrate"]}
    probe_adapter(section)
    network = canopen.Network(open_bus(section))
    network.NOTIFIER_CYCLE = 0.05  # disconnect waits for one notifier cycle
    network.connect()  # the bus is there: this starts canopen's notifier on it
    try:
        node = network.add_node(s["node_id"], s["eds"] or _eds_path())
    except Exception as e:  # canopen's EDS parser raises many types
        network.disconnect()
        raise DriveError("--eds %s cannot be loaded: %s" % (s["eds"] or _eds_path(), e)) from None
    node.sdo.RESPONSE_TIMEOUT = s["sdo_timeout"]
    return network, node


def _run(args, action):
    from host.ports.can_open import CanOpenError
    from robbit.commands.exits import EXIT_DEVICE, EXIT_USAGE

    try:
        s = settings(args)
        network, node = _open(s)
    except DriveError as e:
        print("robbit epos2: %s" % e, file=sys.stderr)
        return EXIT_USAGE
    except CanOpenError as e:  # the adapter or its library is missing: one line, the fix in it
        print("robbit epos2: %s" % e, file=sys.stderr)
        return EXIT_DEVICE
    try:
        return action(network, node) or 0
    except DriveError as exc:
        print("robbit epos2: %s" % exc, file=sys.stderr)
        return 1
    except SdoAbortedError as exc:
        print("robbit epos2: SDO abort %s (0x%08X)" % (abort_name(exc.code), exc.code), file=sys.stderr)
        return 1
    except (SdoCommunicationError, TimeoutError) as exc:
        print("robbit epos2: no answer from node %d: %s (is the drive powered, the node id and bitrate right?)"
              % (s["node_id"], exc), file=sys.stderr)
        return 1
    finally:
        network.disconnect()


_BUS_OPTIONS = (("config", "--config"), ("interface", "--interface"), ("channel", "--channel"),
                ("bitrate", "--bitrate"), ("node_id", "--node-id"), ("eds", "--eds"),
                ("sdo_timeout", "--sdo-timeout-s"))


def _next(args, action, why=None, node_id=None):
    """``next: robbit epos2 <the bus options given> ACTION``, on stderr: stdout stays the
    drive's answers, for scripts."""
    from robbit.commands.next_step import say

    words = ["epos2"]
    for key, opt in _BUS_OPTIONS:
        value = node_id if key == "node_id" and node_id is not None else getattr(args, key, None)
        if value is not None:
            words += [opt, str(value)]
    say(words + list(action), why=why, stream=sys.stderr)


def _cmd_scan(args):
    def action(network, node):
        ids = scan(network, args.wait)
        for i in ids:  # one line per node, what the number is beside it
            print("node id %d answers (0x1000 read)" % i)
        if not ids:
            print("no nodes found")
        if not ids:
            _next(args, ["scan"], why="after checking the drive's power, the CAN wiring and its 120 ohm "
                                       "terminations and the bitrate")
            return 1
        mine = getattr(args, "node_id", DEFAULTS["node_id"])
        _next(args, ["info"], node_id=None if mine in ids else ids[0],
              why="node %d answers" % (mine if mine in ids else ids[0]))
        return 0

    return _run(args, action)


def _cmd_info(args):
    def action(network, node):
        for key, value in read_info(node).items():
            if value is None:
                text = "absent on this drive"
            elif key in HEX32:
                text = "0x%08X" % value
            elif key in HEX16:
                text = "0x%04X" % value
            else:
                text = str(value)
            what = INFO_TEXT.get(key)
            if value is not None and what is not None:
                text += " " + what(value)
            print("%-20s %s" % (key, text))
        _next(args, ["faults"], why="a drive in FAULT will not enable")

    return _run(args, action)


def _cmd_faults(args):
    def action(network, node):
        register, codes = read_faults(node)
        print("error register 0x%02X" % register)
        for code in codes:
            print("0x%04X %s" % (code & 0xFFFF, fault_name(code & 0xFFFF)))
        if not codes:
            print("no errors in history")
        if register or codes:
            _next(args, ["clear-faults"], why="after the cause is fixed")
        else:
            _next_setup(args)

    return _run(args, action)


def _cmd_clear_faults(args):
    def action(network, node):
        sw = clear_faults(node)
        print("statusword 0x%04X %s" % (sw, cia402.state_name(cia402.state_of(sw))))
        if sw & cia402.SW_FAULT:
            _next(args, ["faults"], why="the fault is still there: its cause first")
            return 1
        _next_setup(args)
        return 0

    return _run(args, action)


def _next_setup(args):
    _next(args, ["configure-pdo"], why="if info's motor data is not your motor's, first write-motor with "
                                        "--continuous-mA, --output-mA, --pole-pairs from its data sheet")


def _cmd_write_motor(args):
    values = {o.option: getattr(args, o.option) for o in DRIVE_SETUP}
    if all(v is None for v in values.values()):
        print("robbit epos2 write-motor: give at least one of %s"
              % " ".join(_option(o.option) for o in DRIVE_SETUP), file=sys.stderr)
        return 2

    def action(network, node):
        for line in write_motor(node, **values):
            print("written %s" % line)
        _next(args, ["configure-pdo"], why="then store: until then a power cycle loses what was written")

    return _run(args, action)


def _cmd_configure_pdo(args):
    index = pdo.VELOCITY_AVERAGED if args.velocity == "averaged" else pdo.VELOCITY_ACTUAL

    def action(network, node):
        configure_pdo(node, index)
        print("RPDO1 [6040 2030] type 255, TPDO1 [6041 %04X] type 1, TPDO2 [6064 6078] type 1; "
              "RPDO2-4, TPDO3-4 disabled" % index)
        _next(args, ["store"], why="keeps the mapping and the motor data over a power cycle")

    return _run(args, action)


def _cmd_store(args):
    def action(network, node):
        store(node)
        print("parameters stored")
        from robbit.commands.next_step import say

        config = getattr(args, "config", None)
        say(["run", "--config", config or "lab.toml", "--check"], stream=sys.stderr,
            why="the drive is commissioned; %s" % ("then without --check: pre-flight and arm" if config else
                                                  "copy lab.example.toml to lab.toml with this [can] first"))

    return _run(args, action)
