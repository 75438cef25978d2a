"""`robbit brake build|flash` as a user runs it: one line and a non-zero status for each
mistake, the avrdude command on --dry-run, the size report after a build."""

import os
import subprocess
import sys

import pytest

from host import brake_build
from tests.support.need import need

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def robbit(*args):
    return subprocess.run([sys.executable, "-m", "robbit", "brake", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)


def test_flash_dry_run_prints_the_avrdude_command(tmp_path):
    hexfile = tmp_path / "b.hex"
    hexfile.write_text(":00000001FF\n")
    r = robbit("flash", "--port", "/dev/ttyACM9", "--hex", str(hexfile), "--dry-run")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == ("avrdude -p atmega328p -c arduino -P /dev/ttyACM9 -b 115200 -D -U flash:w:%s:i"
                                % hexfile)


@pytest.mark.parametrize("args, needle", [
    (("flash", "--port", "/dev/ttyACM9", "--hex", "/nonexistent/b.hex"), "no image /nonexistent/b.hex"),
    (("flash", "--port", "/dev/robbit-no-such-port", "--hex", __file__), "no port /dev/robbit-no-such-port"),
    ((), "say what to do"),
])
def test_mistakes_are_one_line_and_non_zero(args, needle):
    if args and "no-such-port" in args[2] and subprocess.run(["which", "avrdude"], capture_output=True).returncode:
        pytest.skip("avrdude not installed: the port is checked after it")
    r = robbit(*args)
    assert r.returncode == 2
    assert needle in r.stderr and "Traceback" not in r.stderr
    assert len([ln for ln in r.stderr.splitlines() if ln.startswith("robbit brake")]) == 1


def test_build_reports_flash_and_ram_against_the_uno():
    why = brake_build.missing_toolchain()
    need(not why, why)
    r = robbit("build")
    assert r.returncode == 0, r.stderr
    assert "flash" in r.stdout and "of 32768" in r.stdout and "of 2048" in r.stdout
    assert "arduino_brake.hex" in r.stdout


def test_a_rebuild_never_shows_a_half_written_image(tmp_path):
    """Another test worker (or `robbit brake build` in a second terminal) rebuilding the
    image while a simulated board loads it: every read of the .elf and .hex is a whole
    file, the old one or the new one (the build writes beside them, then renames)."""
    import threading

    from host import brake_build
    from tests.support.need import need_avr

    need_avr()
    out = tmp_path / "arduino_brake"
    first = brake_build.build(out_dir=out, core_dir=tmp_path / "core")
    whole = {first.elf.read_bytes(), first.hex.read_bytes()}
    done = threading.Event()

    def rebuild():
        try:
            for _ in range(3):
                brake_build.build(out_dir=out, core_dir=tmp_path / "core")
        finally:
            done.set()

    t = threading.Thread(target=rebuild)
    t.start()
    reads = 0
    while not done.is_set():
        for path in (first.elf, first.hex):
            assert path.read_bytes() in whole  # the same sources build the same bytes
            reads += 1
    t.join()
    assert reads > 10 and not list(out.glob(".*.tmp"))
