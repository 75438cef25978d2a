"""Fixtures the test files share, each with one named shape (tests/support builds them).

- ``drive``: a Drive (channel, emu, setup), the emulated EPOS2 in real time on its own
  virtual CAN channel; a module sets it up otherwise by its own ``drive_options``
  fixture (a DriveOptions; parametrize that fixture for several setups)
- ``node``: a CanopenNode (drive, remote, network), canopen's RemoteNode on ``drive``
- ``brake``: the brake emulator on a pty (PtyBrakeEmulator: its ``path``), 50 ms boot
- ``rig``: the EPOS2 lock-step Rig, commissioned, its drive having raised the spurious
  power-up fault
- ``run_folder``: a RunFolder for ``robbit run --folder`` (tmp_path/rec)
- ``image``: the brake sketch's AVR image, built once per module (skips without the toolchain)
- ``fake_mpremote``: a FakeMpremote (board, log) on PATH
"""

from __future__ import annotations

from collections.abc import Iterator

import os

import pytest

from sim_plant.brake_emulator import PtyBrakeEmulator
from sim_plant.epos2_emulator import EmulatorConfig
from tests.support.brake import pty_brake
from tests.support.deploy import FakeMpremote, install_fake_mpremote
from tests.support.drive import CanopenNode, Drive, DriveOptions, canopen_node, running_drive
from tests.support.epos2_rig import POWERUP_FAULT, Rig, started_rig
from tests.support.need import need_avr
from tests.support.runs import RunFolder


@pytest.fixture
def drive_options() -> DriveOptions:
    """How ``drive`` is built: the emulator's defaults (set up with EPOS Studio)."""
    return DriveOptions()


@pytest.fixture
def drive(drive_options: DriveOptions) -> Iterator[Drive]:
    with running_drive(drive_options) as d:
        yield d


@pytest.fixture
def node(drive: Drive) -> Iterator[CanopenNode]:
    with canopen_node(drive) as n:
        yield n


@pytest.fixture
def brake() -> Iterator[PtyBrakeEmulator]:
    with pty_brake() as b:
        yield b


@pytest.fixture
def rig() -> Iterator[Rig]:
    with started_rig(emu_config=EmulatorConfig(powerup_fault=POWERUP_FAULT)) as r:
        yield r


@pytest.fixture
def run_folder(tmp_path) -> RunFolder:
    return RunFolder(tmp_path / "rec")


@pytest.fixture(scope="module")
def hil_run_folder(tmp_path_factory) -> str:
    """The folder of a 2 s lock-step ``robbit hil --no-plots`` run, made once per test
    module (the module's tests may add files to it: a report, measured.json)."""
    from robbit.cli import main

    out = tmp_path_factory.mktemp("hil")
    assert main(["hil", "--duration-s", "2", "--out", str(out), "--no-plots"]) == 0
    (folder,) = [os.path.join(out, d) for d in os.listdir(out)]
    return folder


@pytest.fixture(scope="module")
def image(tmp_path_factory):
    """The brake sketch built for the Uno (host.brake_build.build's BuildResult: elf, hex, sizes)."""
    from host import brake_build

    need_avr()
    return brake_build.build(out_dir=tmp_path_factory.mktemp("avr") / "arduino_brake")


@pytest.fixture
def fake_mpremote(tmp_path, monkeypatch) -> FakeMpremote:
    return install_fake_mpremote(tmp_path, monkeypatch)


# Test files that measure wall-clock timing (real-time pacing, deadlines, latencies,
# processes that answer within a time): marked `wallclock`, which `scripts/test` runs in a
# second phase in one process, with the machine to itself, after the rest on two xdist
# workers.
WALLCLOCK_FILES = frozenset((
    "test_hil_realtime.py", "test_realtime_stop.py", "test_brake_avr_realtime.py", "test_brake_avr_rig.py",
    "test_rig.py", "test_rig_tmux.py", "test_lab_run.py", "test_realtime_sched.py", "test_pacing.py",
    "test_brake_pty.py", "test_brake_avr.py", "test_micropython.py", "test_json_keys.py",
    "test_campaign_tmux.py"))


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.path.name in WALLCLOCK_FILES:
            item.add_marker(pytest.mark.wallclock)
