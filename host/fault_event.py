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



def fault_cause(row: dict) -> str | None:
    """What caused the fault of a fault row (fault_event's), in words, or None: the
    brake link's fault for a brake link fault, the drive client's error text for a
    drive fault, else the detail word where there is one."""
    name = row.get("fault")
    if name == "brake link" and row.get("brake") not in (None, "", "none"):
        return row["brake"]
    if name == "drive fault" and row.get("drive") not in (None, "", "ok"):
        return row["drive"]
    if row.get("detail") not in (None, "", "0x0"):
        return "detail %s" % row["detail"]
    return None


def fault_words(row: dict) -> str:
    """A fault row in words with its cause, for a person: "brake link: missed brake
    deadline", "drive fault: fault heartbeat lost (0x8130)", or the name alone."""
    cause = fault_cause(row)
    name = row.get("fault", "fault")
    return name if cause is None else "%s: %s" % (name, cause)
