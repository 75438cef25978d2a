"""The C++ brake core under AddressSanitizer and UBSan (tests/fuzz/brake_fuzz.cpp),
driven in batches and compared frame for frame with the Python parser."""

import os
import pathlib
import shutil
import struct
import subprocess

from tests.fuzz.targets import parse_all

ROOT = pathlib.Path(__file__).resolve().parent.parent.parent
SRC = ROOT / "firmware" / "arduino_brake"
DRIVER = pathlib.Path(__file__).resolve().parent / "brake_fuzz.cpp"
SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all"]


def build(out_dir):
    """Compile the driver with the core (as tests/test_brake_cpp.py builds the core);
    returns the executable's path. Raises RuntimeError with g++'s output."""
    gxx = shutil.which("g++")
    if gxx is None:
        raise RuntimeError("g++ not installed")
    exe = pathlib.Path(out_dir) / "brake_fuzz"
    cmd = [gxx, "-std=c++11", "-O1", "-g", "-Wall", "-Wextra", "-Werror", *SANITIZE, "-I", str(SRC), "-o",
           str(exe), str(DRIVER), str(SRC / "brake_protocol.cpp")]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    if r.returncode != 0:
        raise RuntimeError(r.stderr[-3000:])
    return exe


def run_batch(exe, inputs, timeout_s=120):
    """Run ``inputs`` (byte strings) through the driver; returns one result per input:
    (frames, (frames, crc_errors, length_errors, board_bytes, bad_output, bad_angle)).
    Raises AssertionError on a sanitizer report or a crash (with its output)."""
    blob = b"".join(struct.pack("<I", len(x)) + x for x in inputs)
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=0", UBSAN_OPTIONS="print_stacktrace=1")
    r = subprocess.run([str(exe)], input=blob, capture_output=True, timeout=timeout_s, env=env)
    assert r.returncode == 0, "C++ core crashed (exit %d): %s" % (r.returncode, r.stderr.decode()[-3000:])
    results, frames = [], []
    for line in r.stdout.decode().splitlines():
        parts = line.split()
        if parts[0] == "F":
            frames.append((int(parts[1]), int(parts[2]), bytes.fromhex(parts[3]) if len(parts) > 3 else b""))
        else:
            results.append((frames, tuple(int(x) for x in parts[1:])))
            frames = []
    assert len(results) == len(inputs), "driver answered %d of %d inputs" % (len(results), len(inputs))
    return results


def check_against_python(inputs, results):
    """The C++ parser finds exactly the frames the Python parser finds; the board only
    ever sends well-formed frames and servo angles within 0-180 deg."""
    for data, (frames, counters) in zip(inputs, results):
        py_frames, py_counters = parse_all(data)
        assert frames == py_frames, "C++ and Python parsers disagree on %s" % data.hex()
        assert counters[:3] == py_counters[:3], (counters, py_counters, data.hex())
        assert counters[4] == 0, "the board sent a malformed frame for input %s" % data.hex()
        assert counters[5] == 0, "servo angle beyond 180 deg for input %s" % data.hex()
