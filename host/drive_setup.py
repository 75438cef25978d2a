"""The EPOS2's motor and sensor setup: one table of its objects, read by the lab
pre-flight (``read_drive_setup``, ``setup_mismatches``) and written by ``robbit epos2
write-motor``.

Each row names the drive object (index, sub), what it is, its unit and the range of its
type, the ``write-motor`` option that writes it and the lab file's [drive] field that
pre-flight compares it with (None: pre-flight does not look at it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from firmware.epos2 import sdo
from firmware.epos2.client import Epos2Client
from firmware.measurement import Measurement
from firmware.ticks import ticks_diff
from host.ports.serial_port import MicrosecondClock


# a frozen dataclass, not a NamedTuple: a tuple's field ``index`` would shadow tuple.index
@dataclass(frozen=True)
class DriveObject:
    """One motor or sensor object of the drive (see the module docstring)."""

    option: str  # robbit epos2 write-motor's option key (--motor-type, --continuous-mA ...)
    index: int
    sub: int
    what: str
    unit: str
    lo: int  # the object's type range on the EPOS2 70/10 (REFERENCE.md: 0x6410 sub 1-5
    # UNSIGNED16/16/8/32/16, 0x2210:01 UNSIGNED32, 0x2210:02 UNSIGNED16; 0x6402 UNSIGNED16 as
    # maxon's EPOS EDS gives it, unconfirmed for the EPOS2); the drive refuses what is
    # beyond its own limits
    hi: int
    lab_field: str | None  # the [drive] field pre-flight compares it with


# in the order write-motor writes them (the motor type first: the drive derives the rest from it)
DRIVE_SETUP: tuple[DriveObject, ...] = (
    DriveObject("motor_type", 0x6402, 0, "motor type (1 DC, 10 EC sinus, 11 EC block)", "", 0, 0xFFFF,
                "motor_type"),
    DriveObject("continuous_mA", 0x6410, 1, "continuous current limit", "mA", 0, 0xFFFF, "continuous_current_mA"),
    DriveObject("output_mA", 0x6410, 2, "output current limit", "mA", 0, 0xFFFF, "output_current_mA"),
    DriveObject("pole_pairs", 0x6410, 3, "pole pairs", "", 0, 0xFF, "pole_pairs"),
    DriveObject("max_rpm", 0x6410, 4, "maximal speed", "rpm", 0, 0xFFFFFFFF, None),
    DriveObject("thermal_ds", 0x6410, 5, "winding thermal time constant", "0.1 s", 0, 0xFFFF, None),
    # UNSIGNED32 on the EPOS2 (16..2,500,000; REFERENCE.md third round), not the EPOS's UNSIGNED16
    DriveObject("encoder_pulses", 0x2210, 1, "encoder pulses per turn", "", 0, 0xFFFFFFFF, "encoder_pulses"),
    DriveObject("sensor_type", 0x2210, 2, "position sensor type (1 encoder with index, 2 without, 3 hall)", "", 0,
                0xFFFF, "sensor_type"),
)

# the order pre-flight reads and reports the lab's fields in (its SDO reads in can.log,
# its report line in events.jsonl)
PREFLIGHT_ORDER = ("motor_type", "pole_pairs", "encoder_pulses", "sensor_type", "continuous_current_mA",
                   "output_current_mA")
PREFLIGHT_OBJECTS: tuple[DriveObject, ...] = tuple(
    next(o for o in DRIVE_SETUP if o.lab_field == f) for f in PREFLIGHT_ORDER)

FIX_HINT = " (set the drive up with EPOS Studio or `robbit epos2 write-motor`, or fix [drive])"


def read_drive_setup(client: Epos2Client, clock: MicrosecondClock, meas: Measurement,
                     poll: Callable[[int], None] | None = None) -> dict[str, int]:
    """Blocking SDO reads of the motor and sensor setup (before commissioning; never in
    the loop) through the ``firmware.epos2.client.Epos2Client`` ``client``:
    {lab field: value}, or raises RuntimeError naming the object that failed.
    ``poll(now_us)`` runs while an answer is awaited (the brake link's service)."""
    out: dict[str, int] = {}
    t0 = clock.ticks_us()
    for obj in PREFLIGHT_OBJECTS:
        assert obj.lab_field is not None, "PREFLIGHT_OBJECTS are the rows with a lab field"
        st = _upload(client, clock, meas, obj, t0, poll)
        if st != sdo.DONE:
            raise RuntimeError("reading 0x%04X:%02X: %s" % (obj.index, obj.sub, client.sdo.describe()))
        out[obj.lab_field] = client.sdo.value
    return out


def _upload(client: Epos2Client, clock: MicrosecondClock, meas: Measurement, obj: DriveObject, t0: int,
            poll: Callable[[int], None] | None) -> int:
    """One object's SDO upload to its end (firmware.epos2.sdo status). A drive still
    booting (or an adapter still opening) does not answer yet: asked again within the
    boot-up bound from ``t0`` [ticks us]; an abort is an answer and final."""
    while True:
        st = sdo.BUSY if client.sdo.upload(clock.ticks_us(), obj.index, obj.sub) == 0 else sdo.SEND_FAILED
        while st == sdo.BUSY:
            now = clock.ticks_us()
            client.read(now, meas)  # the SDO answer arrives through the client's port
            st = client.sdo.poll(now)
            if st == sdo.BUSY and poll is not None:
                poll(now)
        if st != sdo.TIMEOUT or ticks_diff(clock.ticks_us(), t0) > client.config.bootup_timeout_us:
            return st


def setup_mismatches(values: dict[str, int], drive_cfg: dict[str, int], command_mA: int = 0
                     ) -> list[tuple[str, int, int | str]]:
    """Every (field, drive value, expected) where the drive is not set up as the lab file
    says. A current of 0 in the lab file means "leave the drive's": then the drive's
    output limit must admit the controller's command ``command_mA`` (else the torque
    would be clipped); a non-zero one is written at commissioning."""
    out: list[tuple[str, int, int | str]] = []
    for obj in PREFLIGHT_OBJECTS:
        field = obj.lab_field
        assert field is not None, "PREFLIGHT_OBJECTS are the rows with a lab field"
        expected = drive_cfg[field]
        got = values[field]
        if field == "output_current_mA":
            if expected == 0 and got < command_mA:
                out.append((field, got, ">= %d (the controller's current)" % command_mA))
            continue
        if field == "continuous_current_mA":
            continue  # written at commissioning when set; the drive's own limits bound it
        if got != expected:
            out.append((field, got, expected))
    return out


def setup_detail(values: dict[str, int], mismatches: list[tuple]) -> str:
    """The pre-flight report's text for the setup: every mismatch and the fix, or the
    values read."""
    if mismatches:
        return "; ".join("%s: drive %s, expected %s" % m for m in mismatches) + FIX_HINT
    return ", ".join("%s %d" % (f, values[f]) for f in PREFLIGHT_ORDER)


def read_error_history(client: Epos2Client, clock: MicrosecondClock, meas: Measurement,
                       poll: Callable[[int], None] | None = None) -> tuple[int, list[int]]:
    """(number of entries, the newest EMCY codes first, at most 5) of the drive's error
    history 0x1003, by blocking SDO reads (never in the loop; ``poll`` as for
    read_drive_setup); RuntimeError naming the object that failed."""
    t0 = clock.ticks_us()

    def one(sub: int) -> int:
        obj = DriveObject("error_history", 0x1003, sub, "error history", "", 0, 0xFFFFFFFF, None)
        if _upload(client, clock, meas, obj, t0, poll) != sdo.DONE:
            raise RuntimeError("reading 0x1003:%02X: %s" % (sub, client.sdo.describe()))
        return int(client.sdo.value)

    count = one(0)
    return count, [one(i) for i in range(1, min(count, 5) + 1)]
