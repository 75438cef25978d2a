"""A heartbeat that left the drive before it handled our NMT start still reports
pre-operational: that is no fault. Once the drive said operational, a change is."""

import can

from firmware.epos2 import emcy
from firmware.epos2.client import DONE
from tests.support.epos2_rig import Rig


def _heartbeat(rig, state):
    rig.emu_bus.send(can.Message(arbitration_id=0x701, data=[state], is_extended_id=False))
    rig.advance(1000)
    rig.client.read(rig.clock.now, rig.meas)


def test_preoperational_heartbeat_right_after_nmt_start_is_tolerated():
    rig = Rig()
    assert rig.commission() == DONE
    _heartbeat(rig, 0x7F)
    assert rig.client.fault == 0
    _heartbeat(rig, 0x05)  # operational
    assert rig.client.fault == 0
    _heartbeat(rig, 0x7F)  # and back: the drive left OPERATIONAL
    assert rig.client.fault == emcy.DRIVE_NOT_OPERATIONAL


def test_never_operational_after_the_grace_is_a_fault():
    rig = Rig()
    assert rig.commission() == DONE
    rig.advance(rig.client.config.heartbeat_timeout_us + 1000)
    _heartbeat(rig, 0x7F)
    assert rig.client.fault == emcy.DRIVE_NOT_OPERATIONAL
