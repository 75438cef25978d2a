"""Commissioning checks the drive's own output current limit against what the
controller will command: a configured torque must never be silently clipped."""

from firmware.epos2.client import DONE, FAILED, Epos2Config
from tests.support.epos2_rig import Rig


def test_enough_output_current_passes():
    rig = Rig(client_config=Epos2Config(required_output_current_mA=1248))  # drive default 10000 mA
    assert rig.commission() == DONE


def test_too_low_output_current_fails_by_name_before_enabling():
    rig = Rig(client_config=Epos2Config(required_output_current_mA=1248))
    # a drive whose stored motor data limit it to 1 A (survives the NMT reset at start-up)
    rig.emu.dictionary.stored[0x6410] = {1: (800).to_bytes(2, "little"), 2: (1000).to_bytes(2, "little")}
    assert rig.commission() == FAILED
    text = rig.client.error_text()
    assert "0x6410:02 is 1000, below the 1248" in text
    assert rig.emu.state != 4  # never reached OPERATION ENABLED
