"""``robbit deploy`` against the emulated board (QEMU, host/mcu_image.py) through the real
``mpremote`` on the emulated UART's pseudo-terminal, as a USB board is reached: the
probe reads its release, .mpy format, heap and file system, and the deploy refuses
the board before writing anything, saying why (its heap is too small for the tick:
host/board_probe.tick_budget_refusal). The emulated board has no file system
(the probe reads -1), so copying the files and booting main.py cannot be exercised
here. A missing qemu or image skips locally and fails under CI=true."""

from __future__ import annotations

import re
import select
import subprocess
import time
from collections.abc import Iterator

import pytest

from host import board_probe as B
from host import mcu_budget as MB
from tests.support.deploy import run_cli
from tests.support.need import need, need_mcu


@pytest.fixture
def qemu_pty() -> Iterator[str]:
    """An emulated mps2-an385 running MicroPython; yields its UART's /dev/pts/N."""
    need_mcu()
    from host.mcu_image import find_image, qemu_command

    proc = subprocess.Popen(qemu_command("mps2-an385", find_image("mps2-an385")), stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        assert proc.stdout is not None
        line = b""
        deadline = time.monotonic() + 10
        while b"\n" not in line and time.monotonic() < deadline:
            if select.select([proc.stdout], [], [], 1.0)[0]:
                line += proc.stdout.read1(4096)
        m = re.search(rb"/dev/pts/\d+", line)
        assert m, line
        yield m.group(0).decode()
    finally:
        proc.kill()
        proc.wait()
        if proc.stdout is not None:
            proc.stdout.close()


def _mpremote() -> str:
    from host.deploy import DeployError, find_mpremote

    try:
        return find_mpremote()
    except DeployError as e:
        need(False, "mpremote: %s" % e)
        raise


def test_the_probe_reads_the_emulated_board_over_its_uart(qemu_pty):
    info = B.probe_board(qemu_pty, _mpremote(), timeout_s=60)
    assert info.name == "micropython" and info.version[:2] == (1, 29) and info.mpy & 0x3FF == 0x306
    assert info.machine == "mps2-an385_with_Cortex-M3"
    assert 100_000 < info.heap_free <= info.heap_total < 200_000
    assert info.fs_free == -1  # no file system in this build: nowhere to copy the firmware to
    assert info.freq_hz == 0  # the qemu port has no machine.freq()


def test_deploy_refuses_the_emulated_board_before_writing(qemu_pty, tmp_path):
    _mpremote()
    status, out, err = run_cli(["deploy", "--port", qemu_pty, "--staging", str(tmp_path / "s")])
    assert status == 1, out + err
    assert err.startswith("robbit deploy: ") and err.count("\n") == 1, err
    assert "bytes of free heap" in err and "%d bytes needed" % MB.heap_needed_bytes() in err, err
