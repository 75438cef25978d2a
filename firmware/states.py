"""Controller states and fault causes as small ints, with their names."""

from firmware.compat import const

IDLE = const(0)
CHARGE = const(1)
BRAKE = const(2)
FLIGHT = const(3)
FAULT = const(4)
STOP = const(5)

STATE_NAMES = ("IDLE", "CHARGE", "BRAKE", "FLIGHT", "FAULT", "STOP")

FAULT_NONE = const(0)
FAULT_STALE = const(1)  # measurement older than the freshness bound
FAULT_MISSING = const(2)  # no measurement received yet in an active state
FAULT_DRIVE = const(3)  # drive reported a fault (EMCY, statusword fault bit)
FAULT_BRAKE_LINK = const(4)  # brake link error, missed deadline, lost heartbeat
FAULT_OVERSPEED = const(5)  # relative flywheel speed above the configured limit
FAULT_BOUNDS = const(6)  # measurement outside physical bounds
FAULT_OVERRUN = const(7)  # control loop overran its period (raised by the loop)
FAULT_EXTERNAL = const(8)  # any other cause raised by the host through fault()
FAULT_SENSOR = const(9)  # speed implausible: no rise under torque (stuck), or a jump
FAULT_CURRENT = const(10)  # motor current beyond the command: the drive is not following
FAULT_BRAKE_STOP = const(11)  # brake commanded, the flywheel not stopped in time (servo stall)

FAULT_NAMES = (
    "none",
    "stale measurement",
    "missing measurement",
    "drive fault",
    "brake link",
    "flywheel overspeed",
    "measurement out of bounds",
    "control loop overrun",
    "external fault",
    "implausible speed (encoder stuck or jumping)",
    "motor current beyond command",
    "brake not stopping the flywheel",
)


def state_name(state):
    """Name of a state code, or 'state <n>' for an unknown one."""
    if 0 <= state < len(STATE_NAMES):
        return STATE_NAMES[state]
    return "state %d" % state


def fault_name(code):
    """Name of a fault code, or 'fault <n>' for an unknown one."""
    if 0 <= code < len(FAULT_NAMES):
        return FAULT_NAMES[code]
    return "fault %d" % code
