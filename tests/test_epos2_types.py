"""The EPOS2 70/10's data types and limits (not the older EPOS's) in our EDS, in the
emulator and in what the client and the commands write (issue 28, item 1): the values
are REFERENCE.md's, written here as literals; the emulator refuses a download of the
wrong length (0x06070010) as the drive does."""

import argparse

import canopen
import pytest
from canopen.sdo import SdoAbortedError

from firmware.epos2.client import Epos2Config
from robbit.commands import epos2 as cmd
from sim_plant.epos2_emulator import EDS_PATH, EmulatorConfig
from tests.support.drive import DriveOptions


def _abort(fn):
    with pytest.raises(SdoAbortedError) as e:
        fn()
    return e.value.code


def _cli(*argv):
    parser = argparse.ArgumentParser()
    cmd.add_parsers(parser.add_subparsers())
    args = parser.parse_args(["epos2", *argv])
    return args.func(args)


# The EPOS2 70/10's types of the objects our side uses (REFERENCE.md: "Maxon EPOS2 over
# CANopen" and "Added facts"), as literals: neither our EDS nor the emulator's table.
U8, U16, U32, I8, I16, I32 = 5, 6, 7, 2, 3, 4
EPOS2_TYPES = {
    (0x6040, 0): U16, (0x6041, 0): U16, (0x6060, 0): I8, (0x6061, 0): I8, (0x2030, 0): I16,
    (0x6078, 0): I16, (0x2027, 0): I16, (0x606C, 0): I32, (0x2028, 0): I32, (0x6064, 0): I32,
    (0x6410, 1): U16, (0x6410, 2): U16, (0x6410, 3): U8, (0x6410, 4): U32, (0x6410, 5): U16,
    (0x1017, 0): U16, (0x2210, 1): U32, (0x2210, 2): U16,
}


def test_our_eds_and_the_emulator_have_the_epos2s_types():
    """Regression (issue 28, item 1): 0x2210:01 was the older EPOS's UNSIGNED16 16..7500."""
    from sim_plant.epos2_emulator import factory

    for od in (canopen.import_od(EDS_PATH, 1), factory.build_dictionary(1)):
        for (index, sub), typ in EPOS2_TYPES.items():
            obj = od[index] if sub == 0 else od[index][sub]
            assert obj.data_type == typ, "0x%04X:%02X" % (index, sub)
        pulses = od[0x2210][1]
        assert (pulses.min, pulses.max, pulses.default) == (16, 2500000, 500)


def test_every_sdo_write_of_the_client_has_the_drives_length():
    """The drive aborts a download of the wrong length (0x06070010): every write of the
    start-up script and of mapping_script has its object's size on the EPOS2."""
    from firmware.epos2 import startup
    from sim_plant.epos2_emulator import factory

    drive_od = factory.build_dictionary(1)
    for step in startup.build_script(Epos2Config(master_heartbeat_ms=10), 1):
        if step[0] == startup._WRITE:
            _, index, sub, _, size = step
            obj = drive_od[index] if sub == 0 and not hasattr(drive_od[index], "subindices") else drive_od[index][sub]
            assert 8 * size == len(obj), "0x%04X:%02X: %d bytes, the drive's is %d bits" % (index, sub, size, len(obj))


@pytest.mark.parametrize("drive_options", [DriveOptions(config=EmulatorConfig(setup="factory"))])
def test_the_emulator_refuses_a_download_of_the_wrong_length(node):
    """As the EPOS2 does (REFERENCE.md third round): 0x06070010, nothing stored."""
    emu, remote = node.drive.emu, node.remote
    assert _abort(lambda: remote.sdo.download(0x2210, 1, (1024).to_bytes(2, "little"))) == 0x06070010
    assert _abort(lambda: remote.sdo.download(0x6040, 0, (6).to_bytes(4, "little"))) == 0x06070010
    assert emu.dictionary.value(0x2210, 1) == 500
    remote.sdo.download(0x2210, 1, (1024).to_bytes(4, "little"))
    assert emu.dictionary.value(0x2210, 1) == 1024
    assert _abort(lambda: remote.sdo.download(0x2210, 1, (2500001).to_bytes(4, "little"))) == 0x06090031
    assert _abort(lambda: remote.sdo.download(0x2210, 1, (15).to_bytes(4, "little"))) == 0x06090032


@pytest.mark.parametrize("drive_options", [DriveOptions(config=EmulatorConfig(setup="factory"))])
@pytest.mark.parametrize("pulses", [1024, 100000, 2500000])
def test_write_motor_sets_the_encoder_pulses_an_epos2_takes(drive, pulses, capsys):
    """Regression (issue 28, item 1): `write-motor --encoder-pulses 1024` must reach an
    EPOS2 as the 4-byte download it takes (beyond 7500 too)."""
    assert _cli("write-motor", "--interface", "virtual", "--channel", drive.channel,
                "--encoder-pulses", str(pulses)) == 0, capsys.readouterr().err
    assert drive.emu.dictionary.value(0x2210, 1) == pulses
