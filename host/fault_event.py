"""The one record of a controller fault, as events.jsonl and summary.json keep it.

Every driver of the robot (the lab session, the lock-step rig, the board runs) builds
its fault rows here, so that the keys and their order are the same everywhere.
"""

from __future__ import annotations

from firmware.states import fault_name


def fault_event(t_s: float, fault_code: int, detail: int, brake: str, drive: str | None = None) -> dict:
    """The fault row: ``t_s`` [s from the run's start, rounded to 1 us], the fault's
    name, its detail word in hex, the drive client's error text (where the driver has
    a drive client: the board's firmware does not report one) and the brake link's
    fault name, in that key order."""
    row: dict = {"t_s": round(t_s, 6), "fault": fault_name(fault_code), "detail": "0x%X" % detail}
    if drive is not None:
        row["drive"] = drive
    row["brake"] = brake
    return row
