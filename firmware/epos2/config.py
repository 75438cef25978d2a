"""``Epos2Config``: the settings of one EPOS2 link (node, torque constant, current
limits, heartbeats and timeouts), checked at construction. Importable from
``firmware.epos2.client`` too."""

from firmware.compat import const
from firmware.epos2 import cia402, pdo

_INT16_MAX = const(32767)


class Epos2Config:
    """Drive link settings (units in names; floats only used at construction).

    ``current_limit_mA`` clamps every setpoint the client sends; ``output_current_mA``
    and ``continuous_current_mA`` (0x6410 sub2/sub1, 0 = leave the drive's value) are
    written at commissioning. ``heartbeat_ms`` is the drive's producer time (0x1017)
    and ``heartbeat_timeout_us`` the loss bound (0 = no heartbeat supervision);
    ``tpdo_timeout_us`` bounds the gap between TPDO1 frames while running, counted
    from the first ``write`` after commissioning (0 = off).
    ``master_heartbeat_ms`` > 0 makes the client produce its own heartbeat (node
    ``master_node_id``) and configures the drive to consume it (0x1016) with
    ``master_heartbeat_timeout_ms`` and to react by ``abort_connection_option`` (0x6007);
    0 leaves a drive that outlives a dead controller at its last current, so it is on
    by default (10 ms, lost after 50 ms), as in the lab configuration (host/lab_config.py);
    ``robbit run`` refuses to arm without it unless told otherwise. A controller that
    stops cleanly leaves the drive disabled, and the drive then reports the loss
    (EMCY 0x8130, FAULT): the next start-up resets the node.
    """

    def __init__(
        self,
        node_id=1,
        gear=2.4,
        kt_Nm_per_A=0.0534,
        current_limit_mA=4000,
        output_current_mA=0,
        continuous_current_mA=0,
        heartbeat_ms=10,
        heartbeat_timeout_us=35000,
        tpdo_timeout_us=20000,
        velocity_index=pdo.VELOCITY_ACTUAL,
        master_node_id=0x7F,
        master_heartbeat_ms=10,
        master_heartbeat_timeout_ms=50,
        sdo_timeout_us=100000,
        reset_node=True,
        bootup_timeout_us=5000000,
        enable_timeout_us=500000,
        start_up_timeout_us=10000000,
        vendor_id=0x000000FB,
        disable_controlword=cia402.CW_DISABLE_VOLTAGE,
        required_output_current_mA=0,
        abort_connection_option=1,
    ):
        self.node_id = node_id
        self.gear = gear
        self.kt_Nm_per_A = kt_Nm_per_A
        self.current_limit_mA = current_limit_mA
        self.output_current_mA = output_current_mA
        self.continuous_current_mA = continuous_current_mA
        self.heartbeat_ms = heartbeat_ms
        self.heartbeat_timeout_us = heartbeat_timeout_us
        self.tpdo_timeout_us = tpdo_timeout_us
        self.velocity_index = velocity_index
        self.master_node_id = master_node_id
        self.master_heartbeat_ms = master_heartbeat_ms
        self.master_heartbeat_timeout_ms = master_heartbeat_timeout_ms
        self.sdo_timeout_us = sdo_timeout_us
        self.reset_node = reset_node
        self.bootup_timeout_us = bootup_timeout_us
        self.enable_timeout_us = enable_timeout_us
        self.start_up_timeout_us = start_up_timeout_us
        self.vendor_id = vendor_id
        self.disable_controlword = disable_controlword
        # commissioning fails when the drive's output current limit (0x6410:02) is below
        # this (0: not checked), so that a configured torque is never silently clipped
        self.required_output_current_mA = required_output_current_mA
        # 0x6007, what the drive does when it loses our heartbeat (CiA 402): 1 fault
        # (current off, EMCY 0x8130 in the error history, a fault reset needed), 2
        # disable voltage, 3 quick stop; "no action" is never written
        self.abort_connection_option = abort_connection_option
        self._check()

    def _check(self):
        # the settings a drive link cannot work with (ValueError naming the field)
        if not 1 <= self.node_id <= 127:
            raise ValueError("node_id must be 1..127, got %d" % self.node_id)
        if not 0 < self.current_limit_mA <= _INT16_MAX:
            raise ValueError("current_limit_mA must be 1..32767, got %d" % self.current_limit_mA)
        if self.gear <= 0 or self.kt_Nm_per_A <= 0:
            raise ValueError("gear and kt_Nm_per_A must be positive")
        if self.velocity_index not in (pdo.VELOCITY_ACTUAL, pdo.VELOCITY_AVERAGED):
            raise ValueError("velocity_index must be 0x606C or 0x2028")
        if self.heartbeat_ms > 0 and 0 < self.heartbeat_timeout_us <= self.heartbeat_ms * 1000:
            raise ValueError("heartbeat_timeout_us (%d) must exceed one heartbeat period (%d ms)"
                             % (self.heartbeat_timeout_us, self.heartbeat_ms))
        if self.master_heartbeat_ms > 0 and self.master_heartbeat_timeout_ms <= self.master_heartbeat_ms:
            raise ValueError("master_heartbeat_timeout_ms (%d) must exceed master_heartbeat_ms (%d)"
                             % (self.master_heartbeat_timeout_ms, self.master_heartbeat_ms))
        if self.abort_connection_option not in (1, 2, 3):
            raise ValueError("abort_connection_option (0x6007) must be 1 fault, 2 disable voltage or 3 quick stop")
