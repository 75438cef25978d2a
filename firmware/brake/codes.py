"""Brake-link fault codes (``meas.brake_fault``) and board refusal reasons, with names.

Small ints so that the control tick stores them without allocating; the name tables
are for logs and reports, outside the tick.
"""

from firmware.compat import const

FAULT_NONE = const(0)
FAULT_NO_ACK = const(1)  # command not acknowledged after the bounded retries
FAULT_DEADLINE = const(2)  # IN_PLACE not reported before the deadline
FAULT_HEARTBEAT = const(3)  # the board's replies stopped
FAULT_LINK = const(4)  # byte port reported ERR_LINK (device vanished, port closed)
FAULT_NOT_READY = const(5)  # no READY / heartbeat reply within the start-up timeout
FAULT_NAK = const(6)  # the board refused our command
FAULT_BOARD_RESET = const(7)  # unexpected READY: the board rebooted, state lost
FAULT_DESYNC = const(8)  # the board's heartbeat state differs from what it acknowledged

FAULT_NAMES = (
    "none",
    "brake never acknowledged",
    "missed brake deadline",
    "brake heartbeat lost",
    "brake link gone",
    "brake board not ready",
    "brake command refused",
    "brake board reset",
    "brake state mismatch",
)

# NAK reasons (board -> host)
NAK_UNKNOWN_TYPE = const(1)
NAK_BAD_LENGTH = const(2)
NAK_BAD_VALUE = const(3)
NAK_BUSY = const(4)
NAK_STALE = const(5)  # outside the sequence window: replayed, delayed or forged

NAK_NAMES = ("none", "unknown type", "bad length", "bad value", "busy", "stale sequence")


def fault_name(code):
    """Human-readable name of a brake fault code (never raises)."""
    if 0 <= code < len(FAULT_NAMES):
        return FAULT_NAMES[code]
    return "unknown brake fault %d" % code


def nak_name(reason):
    """Human-readable name of a NAK reason (never raises)."""
    if 0 <= reason < len(NAK_NAMES):
        return NAK_NAMES[reason]
    return "unknown NAK reason %d" % reason
