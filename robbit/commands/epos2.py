"""``robbit epos2 scan|info|faults|clear-faults|write-motor|configure-pdo|store``:
commissioning a Maxon EPOS2 with the canopen library's RemoteNode and our EDS.

The functions below the parsers take a connected ``canopen.RemoteNode`` and can be
used from scripts and tests; each ``_cmd_*`` opens the bus from the arguments
(``--interface``/``--channel``/``--bitrate``, any python-can interface).
"""

import sys
import time

import canopen
from canopen.sdo import SdoAbortedError, SdoCommunicationError

from firmware.epos2 import cia402, pdo
from firmware.epos2.emcy import fault_name
from firmware.epos2.sdo import abort_name



def _eds_path():
    import os

    import firmware.epos2

    return os.path.join(os.path.dirname(firmware.epos2.__file__), "epos2.eds")


def add_parsers(sub):
    p = sub.add_parser("epos2", help="Maxon EPOS2 over CANopen: scan, inspect, configure, store")
    p.add_argument("--interface", default="socketcan", help="python-can interface (socketcan, pcan, kvaser, slcan, virtual, ...)")
    p.add_argument("--channel", default="can0", help="python-can channel (can0, PCAN_USBBUS1, /dev/ttyACM0, ...)")
    p.add_argument("--bitrate", type=int, default=1000000, help="bit/s (default 1000000)")
    p.add_argument("--node-id", type=int, default=1, help="EPOS2 node id (default 1)")
    p.add_argument("--eds", default=None, help="EDS file (default firmware/epos2/epos2.eds)")
    p.add_argument("--sdo-timeout", type=float, default=0.5, metavar="S", help="SDO response timeout in s")
    es = p.add_subparsers(dest="epos2_action", metavar="ACTION")
    s = es.add_parser("scan", help="list the node ids that answer on the bus")
    s.add_argument("--wait", type=float, default=0.5, metavar="S", help="time to collect answers (s)")
    s.set_defaults(func=_cmd_scan)
    es.add_parser("info", help="identity, versions, NMT-independent state and motor data").set_defaults(func=_cmd_info)
    es.add_parser("faults", help="error register and error history (0x1001, 0x1003)").set_defaults(func=_cmd_faults)
    es.add_parser("clear-faults", help="fault reset (rising edge of 0x6040 bit 7) and clear 0x1003").set_defaults(
        func=_cmd_clear_faults
    )
    w = es.add_parser("write-motor", help="motor data 0x6410")
    w.add_argument("--continuous-mA", type=int, help="0x6410:1 continuous current limit (mA)")
    w.add_argument("--output-mA", type=int, help="0x6410:2 output current limit (mA)")
    w.add_argument("--pole-pairs", type=int, help="0x6410:3 pole pairs (EC 60 flat: 7)")
    w.add_argument("--max-rpm", type=int, help="0x6410:4 maximal motor speed (rpm)")
    w.add_argument("--thermal-ds", type=int, help="0x6410:5 winding thermal time constant (0.1 s)")
    w.set_defaults(func=_cmd_write_motor)
    c = es.add_parser("configure-pdo", help="RPDO1 [6040,2030], TPDO1 [6041,606C|2028], TPDO2 [6064,6078], sync")
    c.add_argument("--velocity", choices=("actual", "averaged"), default="actual", help="0x606C or 0x2028 in TPDO1")
    c.set_defaults(func=_cmd_configure_pdo)
    es.add_parser("store", help="save all parameters to the drive's flash (0x1010:1 = 'save')").set_defaults(
        func=_cmd_store
    )
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


# -- library functions on a connected RemoteNode -------------------------------------
def scan(network, wait_s=0.5):
    """Node ids that answer an SDO probe of 0x1000 within ``wait_s``."""
    network.scanner.reset()
    network.scanner.search()
    time.sleep(wait_s)
    return sorted(network.scanner.nodes)


def read_info(node):
    """Identity, versions, statusword/state, mode display and motor data."""
    info = {
        "device_type": node.sdo[0x1000].raw,
        "name": node.sdo[0x1008].raw,
        "hardware_version": node.sdo[0x1009].raw,
        "software_version": node.sdo[0x100A].raw,
        "vendor_id": node.sdo[0x1018][1].raw,
        "product_code": node.sdo[0x1018][2].raw,
        "revision": node.sdo[0x1018][3].raw,
        "serial": node.sdo[0x1018][4].raw,
        "heartbeat_ms": node.sdo[0x1017].raw,
    }
    sw = node.sdo[0x6041].raw
    info["statusword"] = sw
    info["state"] = cia402.state_name(cia402.state_of(sw))
    info["mode_display"] = node.sdo[0x6061].raw
    for sub, key in ((1, "continuous_mA"), (2, "output_mA"), (3, "pole_pairs"), (4, "max_rpm"), (5, "thermal_ds")):
        info[key] = node.sdo[0x6410][sub].raw
    return info


def read_faults(node):
    """(error register, [newest first EMCY codes from 0x1003])."""
    register = node.sdo[0x1001].raw
    count = node.sdo[0x1003][0].raw
    codes = [node.sdo[0x1003][i].raw for i in range(1, min(count, 5) + 1)]
    return register, codes


def clear_faults(node):
    """Fault reset on a rising edge of bit 7, then clear the error history."""
    node.sdo[0x6040].raw = cia402.CW_DISABLE_VOLTAGE
    node.sdo[0x6040].raw = cia402.CW_FAULT_RESET
    node.sdo[0x6040].raw = cia402.CW_DISABLE_VOLTAGE
    node.sdo[0x1003][0].raw = 0
    return node.sdo[0x6041].raw


def write_motor(node, continuous_mA=None, output_mA=None, pole_pairs=None, max_rpm=None, thermal_ds=None):
    """Write the given 0x6410 entries (None = leave); continuous first, since the
    drive checks the output limit against it."""
    for sub, value in ((1, continuous_mA), (2, output_mA), (3, pole_pairs), (4, max_rpm), (5, thermal_ds)):
        if value is not None:
            node.sdo[0x6410][sub].raw = value


def configure_pdo(node, velocity_index=pdo.VELOCITY_ACTUAL):
    """Install the firmware's PDO layout (firmware/epos2/pdo.py) with canopen's PDO API.

    The node is put in PRE-OPERATIONAL first: the EPOS2 refuses PDO changes when
    operational (0x0F00FFC0).
    """
    node.nmt.state = "PRE-OPERATIONAL"
    time.sleep(0.01)
    node.rpdo.read()
    node.tpdo.read()
    layout = (
        (node.rpdo[1], (0x6040, 0x2030), pdo.TRANSMISSION_SYNC),
        (node.tpdo[1], (0x6041, velocity_index), pdo.TRANSMISSION_SYNC),
        (node.tpdo[2], (0x6064, 0x6078), pdo.TPDO2_TRANSMISSION),
    )
    for m, objects, transmission in layout:
        m.clear()
        for index in objects:
            m.add_variable(index)
        m.trans_type = transmission
        m.enabled = True
    node.rpdo.save()
    node.tpdo.save()


def enable_current_mode(node, timeout_s=1.0):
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


def store(node):
    """Save all parameters (0x1010:1 = 'save' as UINT32 0x65766173)."""
    node.sdo[0x1010][1].raw = 0x65766173


# -- command wrappers ----------------------------------------------------------------
def _open(args):
    network = canopen.Network()
    network.NOTIFIER_CYCLE = 0.05  # disconnect waits for one notifier cycle
    network.connect(interface=args.interface, channel=args.channel, bitrate=args.bitrate)
    node = network.add_node(args.node_id, args.eds or _eds_path())
    node.sdo.RESPONSE_TIMEOUT = args.sdo_timeout
    return network, node


def _run(args, action):
    try:
        network, node = _open(args)
    except Exception as exc:  # python-can raises many types for a missing interface
        print("robbit epos2: cannot open %s %s: %s" % (args.interface, args.channel, exc), file=sys.stderr)
        return 2
    try:
        return action(network, node) or 0
    except SdoAbortedError as exc:
        print("robbit epos2: SDO abort %s (0x%08X)" % (abort_name(exc.code), exc.code), file=sys.stderr)
        return 1
    except (SdoCommunicationError, TimeoutError) as exc:
        print("robbit epos2: no answer from node %d: %s" % (args.node_id, exc), file=sys.stderr)
        return 1
    finally:
        network.disconnect()


def _cmd_scan(args):
    def action(network, node):
        ids = scan(network, args.wait)
        print(" ".join(str(i) for i in ids) if ids else "no nodes found")
        return 0 if ids else 1

    return _run(args, action)


def _cmd_info(args):
    def action(network, node):
        for key, value in read_info(node).items():
            print("%-18s %s" % (key, ("0x%08X" % value) if key in ("device_type", "vendor_id", "product_code") else value))

    return _run(args, action)


def _cmd_faults(args):
    def action(network, node):
        register, codes = read_faults(node)
        print("error register 0x%02X" % register)
        for code in codes:
            print("0x%04X %s" % (code & 0xFFFF, fault_name(code & 0xFFFF)))
        if not codes:
            print("no errors in history")

    return _run(args, action)


def _cmd_clear_faults(args):
    def action(network, node):
        sw = clear_faults(node)
        print("statusword 0x%04X %s" % (sw, cia402.state_name(cia402.state_of(sw))))
        return 1 if sw & cia402.SW_FAULT else 0

    return _run(args, action)


def _cmd_write_motor(args):
    values = (args.continuous_mA, args.output_mA, args.pole_pairs, args.max_rpm, args.thermal_ds)
    if all(v is None for v in values):
        print("robbit epos2 write-motor: give at least one of --continuous-mA --output-mA --pole-pairs --max-rpm --thermal-ds", file=sys.stderr)
        return 2

    def action(network, node):
        write_motor(node, *values)
        print("0x6410 written")

    return _run(args, action)


def _cmd_configure_pdo(args):
    index = pdo.VELOCITY_AVERAGED if args.velocity == "averaged" else pdo.VELOCITY_ACTUAL

    def action(network, node):
        configure_pdo(node, index)
        print("RPDO1 [6040 2030], TPDO1 [6041 %04X], TPDO2 [6064 6078], transmission type 1" % index)

    return _run(args, action)


def _cmd_store(args):
    def action(network, node):
        store(node)
        print("parameters stored")

    return _run(args, action)
