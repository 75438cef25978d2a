"""The firmware inside a real MicroPython: its plain tests, the runtime bridge, mpy-cross.

Needs Node and tools/micropython (``npm ci`` there). Without them the MicroPython tests
skip with the reason, or fail under CI=true.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from host import micropython_runtime as mpr
from host.micropython_runtime import (
    ControllerRelay,
    ControllerRelayMismatch,
    MicroPythonError,
    MicroPythonSession,
    MicroPythonTimeout,
    MicroPythonUnavailable,
    run_script,
)
from tests.support.need import need

REPO = Path(__file__).resolve().parent.parent
FIRMWARE_TESTS = REPO / "tests" / "firmware"
TEST_MOUNTS = mpr.TEST_MOUNTS


@pytest.fixture(scope="module")
def runtime():
    try:
        return mpr.find_runtime()
    except MicroPythonUnavailable as e:
        need(False, str(e))


@pytest.fixture(scope="module")
def session(runtime):
    s = MicroPythonSession(mounts=TEST_MOUNTS)
    yield s
    s.close()


def _summary(stdout):
    lines = [ln for ln in stdout.splitlines() if ln.startswith("mp_runner: ")]
    assert lines, "no summary line in:\n" + stdout
    words = lines[-1].split()
    return int(words[1]), int(words[3])  # passed, failed


def _cpython_test_count():
    n = 0
    for f in sorted(FIRMWARE_TESTS.glob("test_*.py")):
        mod = __import__("tests.firmware." + f.stem, fromlist=["_"])
        n += sum(1 for k in dir(mod) if k.startswith("test_") and callable(getattr(mod, k)))
    return n


# --- the firmware's plain tests inside MicroPython ---------------------------------------
def test_firmware_tests_pass_inside_micropython(runtime):
    res = run_script(FIRMWARE_TESTS / "mp_runner.py", timeout_s=50.0, mounts=TEST_MOUNTS)
    assert res.returncode == 0, res.stdout + res.stderr
    passed, failed = _summary(res.stdout)
    assert failed == 0, res.stdout
    assert "(micropython)" in res.stdout  # it really ran there, not on CPython
    assert passed == _cpython_test_count(), res.stdout  # every test collected, none lost


def test_runner_reports_failures(runtime, tmp_path):
    shutil.copy(FIRMWARE_TESTS / "mp_runner.py", tmp_path / "mp_runner.py")
    (tmp_path / "test_probe.py").write_text(
        "def test_good():\n    assert 1 + 1 == 2\n\n"
        "def test_bad():\n    assert [1, 2] == [1, 3], 'lists differ'\n"
    )
    (tmp_path / "test_broken.py").write_text("import no_such_module_here\n")
    res = run_script(tmp_path / "mp_runner.py", timeout_s=20.0, mounts=((str(tmp_path), "/tests/firmware"),))
    assert res.returncode == 1
    assert _summary(res.stdout) == (1, 2)
    assert "FAIL tests.firmware.test_probe.test_bad" in res.stdout and "lists differ" in res.stdout
    assert "FAIL tests.firmware.test_broken (import)" in res.stdout


# --- every firmware file compiles with MicroPython's own compiler ------------------------
def _mpy_cross():
    exe = Path(sys.executable).parent / "mpy-cross"
    if exe.exists():
        return [str(exe)]
    found = shutil.which("mpy-cross")
    if found:
        return [found]
    try:
        import mpy_cross  # noqa: F401
    except ImportError:
        return None
    return [sys.executable, "-m", "mpy_cross"]


FIRMWARE_FILES = sorted(p.relative_to(REPO).as_posix() for p in (REPO / "firmware").rglob("*.py"))


@pytest.mark.parametrize("rel", FIRMWARE_FILES)
def test_firmware_file_compiles_with_mpy_cross(rel):
    cmd = _mpy_cross()
    if cmd is None:
        need(False, "mpy-cross not installed (pip install mpy-cross)")
    proc = subprocess.run(cmd + ["-o", os.devnull, str(REPO / rel)], capture_output=True, text=True, timeout=30)
    assert proc.returncode == 0, "%s: %s%s" % (rel, proc.stdout, proc.stderr)


def test_mpy_cross_rejects_what_micropython_lacks(tmp_path):
    cmd = _mpy_cross()
    if cmd is None:
        need(False, "mpy-cross not installed (pip install mpy-cross)")
    bad = tmp_path / "bad.py"
    bad.write_text("def f(x):\n    match x:\n        case 1:\n            return 2\n")
    proc = subprocess.run(cmd + ["-o", os.devnull, str(bad)], capture_output=True, text=True, timeout=30)
    assert proc.returncode != 0


# --- run_script ----------------------------------------------------------------------------
def test_run_script_source_and_exit_status(runtime):
    res = run_script("import sys\nfrom firmware.ticks import ticks_add\nprint(ticks_add(0, -1), sys.implementation.name)\n")
    assert res.returncode == 0 and res.stdout.split() == ["1073741823", "micropython"]
    assert run_script("import sys\nsys.exit(3)\n").returncode == 3
    res = run_script("def f():\n    raise ValueError('boom 42')\nf()\n")
    assert res.returncode == 1 and "ValueError: boom 42" in res.stderr and "line 2" in res.stderr
    with pytest.raises(MicroPythonError, match="boom 42"):
        run_script("raise ValueError('boom 42')\n", check=True)


def test_run_script_timeout_kills(runtime):
    with pytest.raises(MicroPythonTimeout):
        run_script("while True:\n    pass\n", timeout_s=1.0)


def test_run_script_bad_arguments(runtime):
    with pytest.raises(FileNotFoundError):
        run_script(Path("/nonexistent/x.py"))
    with pytest.raises(FileNotFoundError):
        run_script("tests/firmware/no_such_script.py")
    with pytest.raises(ValueError, match="mount source"):
        run_script("pass\n", mounts=(("no_such_dir", "/x"),))
    with pytest.raises(ValueError, match="heap_bytes"):
        run_script("pass\n", heap_bytes=10)


def test_unavailable_names_the_install_command(monkeypatch):
    monkeypatch.setenv("ROBBIT_NODE", "/nonexistent/node")
    with pytest.raises(MicroPythonUnavailable, match="npm ci"):
        mpr.find_runtime()
    monkeypatch.delenv("ROBBIT_NODE")
    monkeypatch.setenv("PATH", "/nonexistent")
    with pytest.raises(MicroPythonUnavailable, match="node not found"):
        mpr.find_node()
    assert not mpr.available()


def test_unavailable_when_package_missing(monkeypatch, runtime):
    monkeypatch.setattr(mpr, "PACKAGE_MJS", REPO / "tools" / "micropython" / "no_such.mjs")
    with pytest.raises(MicroPythonUnavailable, match="npm ci"):
        run_script("pass\n")


# --- MicroPythonSession ----------------------------------------------------------------------
def test_session_exec_call_and_state(session):
    from host.micropython_version import release_text

    assert session.version.startswith(release_text() + ".")
    assert session.exec("import sys\nprint(sys.implementation.name)\nacc = [0]\n") == "micropython\n"
    session.exec("def add(a, b):\n    acc[0] += a + b\n    return '%d %d' % (acc[0], a - b)\n")
    assert session.call_ints("add", [5, -7]) == [-2, 12]
    assert session.call_ints("add", [1 << 30, 0]) == [(1 << 30) - 2, 1 << 30]  # beyond small ints
    session.exec("def up(s):\n    print('got', s)\n    return s.upper()\n")
    session.take_printed()
    assert session.call("up", "tick 7") == "TICK 7"
    assert session.call("up", "") == ""
    assert session.take_printed() == "got tick 7\ngot \n" and session.printed == []


def test_session_errors_are_named_and_recoverable(session):
    with pytest.raises(MicroPythonError, match="ZeroDivisionError"):
        session.exec("1 // 0")
    with pytest.raises(MicroPythonError, match="no callable nothing_here"):
        session.call("nothing_here")
    session.exec("def boom(s):\n    raise KeyError(s)\n")
    with pytest.raises(MicroPythonError, match="KeyError"):
        session.call("boom", "k")
    with pytest.raises(ValueError, match="int32"):
        session.call_ints("boom", [1 << 31])
    with pytest.raises(ValueError, match="single-line"):
        session.call("boom", "a\nb")
    session.exec("def two_lines(s):\n    return 'a\\nb'\n")
    with pytest.raises(MicroPythonError, match="one-line str"):
        session.call("two_lines")
    # still alive and consistent afterwards
    assert session.exec("print(6 * 7)") == "42\n"


def test_session_timeout_and_death(runtime):
    s = MicroPythonSession(timeout_s=60.0)  # Node's start-up on a loaded machine is not what is tested
    s.timeout_s = 0.5
    with pytest.raises(MicroPythonTimeout):
        s.exec("while True:\n    pass\n")
    with pytest.raises(MicroPythonError, match="not running"):
        s.exec("pass")
    s.close()
    s.close()  # idempotent


def test_session_round_trip_is_small(session):
    import time

    session.exec("def echo(s):\n    return s\n")
    times = []
    for i in range(300):
        t = time.perf_counter()
        assert session.call("echo", "%d" % i) == "%d" % i
        times.append(time.perf_counter() - t)
    times.sort()
    assert times[len(times) // 2] < 2e-3  # a loose bound: typically ~20 us on this machine


# --- ControllerRelay ---------------------------------------------------------------------------
def test_relay_reproduces_the_cpython_controller(session):
    from tests.firmware.scenario import N_TICKS, Scenario, format_record

    here = Scenario()
    relay = ControllerRelay(session, brake_latency_ms=5.0)  # the scenario's config
    there = Scenario(controller=relay)
    states = set()
    for k in range(N_TICKS):
        a = format_record(k, here.tick(), here.ctl.hops)
        b = format_record(k, there.tick(), relay.hops)
        assert a == b, "tick %d differs:\n CPython     %s\n MicroPython %s" % (k, a, b)
        states.add(here.ctl.state)
    assert states == {1, 2, 3, 4, 5} and relay.hops >= 10


def test_relay_events_and_bad_config(session):
    from firmware.config import ConfigError
    from firmware.measurement import Measurement
    from firmware.states import CHARGE, FAULT, FAULT_EXTERNAL, IDLE

    relay = ControllerRelay(session)
    assert relay.start() and relay.state == CHARGE
    assert not relay.start()
    m = Measurement()
    m.set_drive(1000, 100, 0, 0x0237)
    out = relay.step(1000, m)
    assert out is relay.out and out.state == CHARGE and out.motor_torque_uNm == 160000 and out.current_mA == 2996
    relay.fault(0)
    assert relay.state == FAULT and relay.fault_code == FAULT_EXTERNAL
    assert relay.step(2000, m).motor_torque_uNm == 0
    assert relay.reset() and relay.state == IDLE
    with pytest.raises(ConfigError, match="motor_torque_Nm"):
        ControllerRelay(session, motor_torque_Nm=5.0)
    with pytest.raises(ValueError, match="int or float"):
        ControllerRelay(session, motor_torque_Nm="0.1")


def test_relay_detects_diverging_config(runtime):
    with MicroPythonSession() as s:
        s.exec(
            "from firmware.config import ControllerConfig\n"
            "_d = ControllerConfig.derive\n"
            "def _skewed(self):\n    _d(self)\n    self.impulse_num += 1\n"
            "ControllerConfig.derive = _skewed\n"
        )
        with pytest.raises(ControllerRelayMismatch, match="impulse_num"):
            ControllerRelay(s)


def test_control_loop_drives_a_relay_like_the_controller(session):
    from firmware.clock import VirtualClock
    from firmware.controller import HopController
    from firmware.loop import ControlLoop
    from firmware.measurement import Measurement
    from firmware.states import FAULT_DRIVE

    class Devices:  # this test's own seam: logs what the loop does to the devices
        def __init__(self):
            self.calls = []
            self.rpm = 0
            self.fault = 0

        def read(self, now_us, meas):
            meas.set_drive(now_us, self.rpm, 0, 0x0237)
            meas.drive_fault = self.fault

        def write(self, now_us, current_mA):
            self.calls.append(("I", current_mA))
            self.rpm += 7 if current_mA else 0

        def poll(self, now_us, meas):
            pass

        def command(self, now_us, engage):
            self.calls.append(("B", engage))
            if engage:
                self.rpm = 0

        def safe(self, now_us):
            self.calls.append("safe")

    from firmware.config import ControllerConfig

    runs = []
    for make in (HopController, lambda cfg: ControllerRelay(session)):
        ctl = make(ControllerConfig())
        dev = Devices()
        clock = VirtualClock((1 << 30) - 100000)
        loop = ControlLoop(clock, ctl, dev, dev, Measurement())
        ctl.start()
        for k in range(600):
            clock.advance_us(1000)
            dev.fault = 0x2310 if k == 500 else 0
            loop.tick()
        runs.append((dev.calls, ctl.hops, ctl.fault_code, ctl.fault_detail))
    assert runs[0] == runs[1]
    assert runs[0][1] >= 1 and runs[0][2] == FAULT_DRIVE and runs[0][3] == 0x2310


def test_cli_entry_points(runtime, capsys, tmp_path):
    assert mpr.cli([]) == 2
    script = tmp_path / "hello.py"
    script.write_text("import sys\nprint('hello', sys.argv[1:])\nsys.exit(4)\n")
    assert mpr.cli(["run", str(script), "a", "b"]) == 4
    assert "hello ['a', 'b']" in capsys.readouterr().out
    assert mpr.cli(["test", "test_config"]) == 0
    assert "failed, 1 modules (micropython)" in capsys.readouterr().out
    assert mpr.cli(["run", str(tmp_path / "missing.py")]) == 1
