"""The per-tick measurement the device clients fill in place (docs/CONTRACTS.md).

Allocation-free: one instance is made at start-up and its int fields are overwritten.
"""


class Measurement:
    """Latest drive and brake sample.

    Fields (all small ints):
    ``stamp_us``: tick at which the drive's TPDO1 was received;
    ``valid``: 0 until the first TPDO1 sample, then 1;
    ``velocity_rpm``: motor shaft speed relative to the body (0x606C or 0x2028);
    ``position_counts``: 0x6064, quadrature counts (4 x encoder lines);
    ``statusword``: 0x6041 as last reported;
    ``current_mA``: 0x6078 actual motor current (extra to the contract, from TPDO2);
    ``drive_fault``: 0 or an EMCY / client fault code (firmware.epos2.emcy);
    ``brake_fault``: 0 or a brake-link fault code; ``brake_engaged``: 0/1 as acknowledged;
    ``brake_in_place``: 1 once the board reported the block where the last command wants it;
    ``brake_engage_in_count``: ENGAGE IN_PLACE reports taken, modulo 256 (one per
    engagement, also one that arrives after the RELEASE went out: the speed hold's travel).
    """

    def __init__(self):
        self.reset()

    def reset(self):
        """Back to the power-up values (no sample, no fault)."""
        self.stamp_us = 0
        self.valid = 0
        self.velocity_rpm = 0
        self.position_counts = 0
        self.statusword = 0
        self.current_mA = 0
        self.drive_fault = 0
        self.brake_fault = 0
        self.brake_engaged = 0
        self.brake_in_place = 0
        self.brake_engage_in_count = 0

    def copy_from(self, other):
        """Overwrite every field with those of ``other`` (no allocation)."""
        self.stamp_us = other.stamp_us
        self.valid = other.valid
        self.velocity_rpm = other.velocity_rpm
        self.position_counts = other.position_counts
        self.statusword = other.statusword
        self.current_mA = other.current_mA
        self.drive_fault = other.drive_fault
        self.brake_fault = other.brake_fault
        self.brake_engaged = other.brake_engaged
        self.brake_in_place = other.brake_in_place
        self.brake_engage_in_count = other.brake_engage_in_count

    def set_drive(self, stamp_us, velocity_rpm, position_counts, statusword):
        """Store one drive sample received at tick ``stamp_us`` and mark it valid."""
        self.stamp_us = stamp_us
        self.velocity_rpm = velocity_rpm
        self.position_counts = position_counts
        self.statusword = statusword
        self.valid = 1
