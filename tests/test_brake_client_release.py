"""The brake client's safe state when the board drops a RELEASE (issue 12's fault matrix
with the AVR board at the experiment's torque): the release is offered until taken."""

from firmware.brake import codes
from firmware.brake import protocol as P
from tests.support.brake import Rig


def test_a_dropped_release_is_offered_until_the_board_takes_it():
    # the board drops commands while the block is in: past the retries the client faults,
    # but keeps offering the RELEASE (same sequence), so the safe state comes when the
    # board answers again (found by the AVR board's fault matrix at the experiment's torque)
    rig = Rig(ack_timeout_us=30000, max_retries=3).ready()
    c = rig.client
    c.command(rig.now, True)
    rig.until(lambda: c.in_place)
    rig.tick(300)
    rig.emu.never_ack = True
    c.command(rig.now, False)
    rig.until(lambda: rig.meas.brake_fault != 0, limit_us=400000)
    assert rig.meas.brake_fault == codes.FAULT_NO_ACK and rig.emu.block_inserted
    n = len(rig.port.sent(P.T_RELEASE))
    rig.tick(300)
    releases = rig.port.sent(P.T_RELEASE)
    assert len(releases) >= n + 5 and len({s for _, s in releases}) == 1  # still offered, same seq
    rig.emu.never_ack = False
    rig.until(lambda: not rig.emu.block_inserted, limit_us=600000)
    assert rig.meas.brake_fault == codes.FAULT_NO_ACK  # the fault stays latched until a reset
