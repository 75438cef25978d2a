"""The C++ protocol core (and the sketch) built with g++ on the host.

Missing g++ skips locally but fails under CI=true: the C++ side must be tested there.
"""

import pathlib
import shutil
import subprocess

import pytest

from tests.support.need import need

ROOT = pathlib.Path(__file__).resolve().parent.parent
SRC = ROOT / "firmware" / "arduino_brake"
VECTORS = ROOT / "tests" / "vectors" / "brake_frames.json"


def gxx():
    path = shutil.which("g++")
    need(path is not None, "g++ not installed (needed to test firmware/arduino_brake)")
    return path


def build(tmp_path, flags):
    exe = tmp_path / "test_brake"
    cmd = [gxx(), "-std=c++11", "-O1", "-g", "-Wall", "-Wextra", "-Werror", *flags, "-o", str(exe),
           str(SRC / "test_brake_protocol.cpp"), str(SRC / "brake_protocol.cpp")]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    return exe, r


@pytest.fixture(scope="module")
def test_exe(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cpp")
    exe, r = build(tmp, ["-fsanitize=address,undefined", "-fno-sanitize-recover=all"])
    if r.returncode != 0 and "sanitize" in r.stderr:  # toolchain without the sanitizer runtimes
        exe, r = build(tmp, [])
    assert r.returncode == 0, r.stderr
    return exe


def test_cpp_core_passes_shared_vectors_and_fuzz(test_exe):
    r = subprocess.run([str(test_exe), str(VECTORS), "30000"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    assert " 0 failures" in r.stdout
    assert "30000 planted frames found" in r.stdout


def test_cpp_test_detects_a_wrong_vector(test_exe, tmp_path):
    """The C++ test must be able to fail: corrupt one expected frame."""
    import json

    doc = json.loads(VECTORS.read_text())
    f = doc["frames"][0]
    f["frame_hex"] = f["frame_hex"][:-2] + ("00" if f["frame_hex"][-2:] != "00" else "01")
    doc["boards"][0]["expected_hex"] = doc["boards"][0]["expected_hex"][:-2] + "ff"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    r = subprocess.run([str(test_exe), str(bad), "10"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1
    assert "encode engage" in r.stderr and "board engage_release" in r.stderr


def test_host_test_is_hidden_from_the_arduino_build():
    """The Arduino build compiles every .cpp in the sketch folder: the host test must
    compile to nothing there. (The sketch itself needs the AVR registers: it is built
    for real, with the Arduino core, by tests/test_brake_avr.py.)"""
    r = subprocess.run([gxx(), "-std=gnu++11", "-fsyntax-only", "-DARDUINO=10819", "-I", str(SRC),
                        str(SRC / "test_brake_protocol.cpp")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr


AVR_MAIN = """
#include "brake_protocol.h"
static void sw(uint8_t, void*) {}
static brake::BrakeBoard board(brake::BoardConfig(), sw, 0);
volatile uint8_t in, out;
volatile uint32_t now;
int main() {
  board.begin(now);
  for (;;) {
    board.receive_byte(in, now);
    board.update(now);
    uint8_t b[16];
    if (board.read_output(b, sizeof b)) out = b[0];
  }
}
"""


def test_core_builds_for_the_uno_with_avr_gcc(tmp_path):
    """16-bit int and 2 KB of RAM: the core must build warning-free and stay small."""
    avr = shutil.which("avr-g++")
    if avr is None:
        pytest.skip("avr-g++ not installed (Debian: gcc-avr avr-libc); optional target check")
    (tmp_path / "main.cpp").write_text(AVR_MAIN)
    elf = tmp_path / "core.elf"
    r = subprocess.run([avr, "-std=gnu++11", "-mmcu=atmega328p", "-Os", "-Wall", "-Wextra", "-Werror",
                        "-I", str(SRC), str(tmp_path / "main.cpp"), str(SRC / "brake_protocol.cpp"), "-o", str(elf)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    size = subprocess.run([shutil.which("avr-size") or "avr-size", str(elf)], capture_output=True, text=True)
    text, data, bss = (int(x) for x in size.stdout.splitlines()[1].split()[:3])
    assert text < 12000 and data + bss < 600, size.stdout  # leaves the Uno room for Servo + Serial
