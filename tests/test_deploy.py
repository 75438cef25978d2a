"""``robbit deploy``: the dry run lists every deployable firmware module with the size of
its compiled .mpy; a fake ``mpremote`` on PATH (tests/support/deploy.py: it records each
call and keeps the files in a folder standing for the board) checks the commands a real
deploy runs; the deployed image then boots in a real MicroPython with fake pyb/machine
peripherals. Missing Node skips the boot test locally but fails it under CI=true."""

import json
import os
import subprocess
import textwrap

import pytest

from host import board_probe as B
from host import deploy as D
from host import micropython_runtime as mp
from tests.support.deploy import FIRMWARE, board_files, calls, plan_rows, run_cli
from tests.support.need import need_micropython


def repo_python_files():
    """firmware/ .py files, less those marked off the board in their first lines."""
    out = []
    for p in FIRMWARE.rglob("*.py"):
        head = "".join(p.read_text().splitlines(True)[:5])
        if "__pycache__" not in p.parts and "robbit: no-deploy" not in head and "robbit: cpython-only" not in head:
            out.append(p.relative_to(FIRMWARE.parent).as_posix())
    return sorted(out)


# -- the dry run ---------------------------------------------------------------------------

def test_dry_run_lists_every_firmware_module_with_mpy_sizes(tmp_path):
    status, out, err = run_cli(["deploy", "--dry-run", "--staging", str(tmp_path)])
    assert status == 0, err
    assert "mpy v6" in out and "nothing written to a board" in out
    rows = plan_rows(out)
    sources = [r[0] for r in rows if r[0].startswith("firmware/")]
    assert sorted(sources) == repo_python_files()
    assert "firmware/board/relay.py" not in sources  # the test relay stays off the board
    assert "firmware/controller.py" in sources and "firmware/board/main.py" in sources
    assert not any(s.endswith((".eds", ".ino", ".cpp", ".h", ".md")) or "test" in s for s in sources)
    for source, target, size in rows:
        if source.startswith("firmware/"):
            assert target == source[:-3] + ".mpy"
            staged = tmp_path / target
            data = staged.read_bytes()
            assert size == len(data) > 0
            assert data[0] == ord("M") and data[1] == 6  # .mpy header, format 6
    # the size is that of mpy-cross's own output for the same file
    one = tmp_path / "one.mpy"
    subprocess.run([D.find_mpy_cross(), "-o", str(one), "-s", "firmware/loop.py", str(FIRMWARE / "loop.py")],
                   check=True)
    assert dict((r[1], r[2]) for r in rows)["firmware/loop.mpy"] == one.stat().st_size
    entry = [r for r in rows if r[1] == "main.py"]
    assert len(entry) == 1 and (tmp_path / "main.py").read_text() == D.BOARD_MAIN_SOURCE
    assert "robbit.json" not in [r[1] for r in rows]


def test_dry_run_without_compiling_lists_sources(tmp_path):
    status, out, err = run_cli(["deploy", "--dry-run", "--no-compile", "--staging", str(tmp_path)])
    assert status == 0, err
    rows = plan_rows(out)
    by_target = dict((r[1], r[2]) for r in rows)
    assert by_target["firmware/controller.py"] == (FIRMWARE / "controller.py").stat().st_size
    assert not any(t.endswith(".mpy") for t in by_target)


def test_dry_run_validates_and_lists_the_config(tmp_path):
    good = tmp_path / "good.json"
    good.write_text(json.dumps({"controller": {"motor_torque_Nm": 0.2}, "board": {"stop_pin": "X1"}}))
    status, out, err = run_cli(["deploy", "--dry-run", "--config", str(good), "--staging", str(tmp_path / "s")])
    assert status == 0, err
    assert ("robbit.json", good.stat().st_size) in [(r[1], r[2]) for r in plan_rows(out)]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"drive": {"gear": 2.4}}))
    status, out, err = run_cli(["deploy", "--dry-run", "--config", str(bad)])
    assert status == 1 and "refused: unknown key drive.gear" in err
    status, out, err = run_cli(["deploy", "--dry-run", "--config", str(tmp_path / "none.json")])
    assert status == 1 and "cannot read the configuration" in err


def test_sources_skip_tests_markers_data_and_non_packages(tmp_path):
    fw = tmp_path / "firmware"
    for rel, text in {
        "__init__.py": "", "a.py": "X = 1\n", "b.py": "# robbit: cpython-only\nimport os\n",
        "c.py": '"""doc"""\n# robbit: no-deploy\n', "late.py": "\n" * 10 + "# robbit: no-deploy\n",
        "test_a.py": "", "tests/__init__.py": "", "tests/t.py": "", "d.eds": "[x]\n",
        "sub/__init__.py": "", "sub/e.py": "", "loose/f.py": "", "_private/__init__.py": "",
    }.items():
        (fw / rel).parent.mkdir(parents=True, exist_ok=True)
        (fw / rel).write_text(text)
    got = [p.relative_to(fw).as_posix() for p in D.firmware_sources(fw)]
    assert got == ["__init__.py", "a.py", "late.py", "sub/__init__.py", "sub/e.py"]
    with pytest.raises(D.DeployError, match="not the firmware package"):
        D.firmware_sources(tmp_path / "sub_missing")


# -- missing tools ---------------------------------------------------------------------------

def test_missing_mpy_cross_is_a_clear_error(monkeypatch):
    monkeypatch.setenv("ROBBIT_MPY_CROSS", "/nonexistent/mpy-cross")
    status, out, err = run_cli(["deploy", "--dry-run"])
    assert status == 1 and "ROBBIT_MPY_CROSS=/nonexistent/mpy-cross" in err and "pip install mpy-cross" in err
    monkeypatch.delenv("ROBBIT_MPY_CROSS")
    with pytest.raises(D.DeployError, match="mpy-cross not found.*pip install mpy-cross"):
        D.find_mpy_cross(search_path="", fallback_dirs=[])
    # --no-compile needs no compiler
    monkeypatch.setenv("ROBBIT_MPY_CROSS", "/nonexistent/mpy-cross")
    status, out, err = run_cli(["deploy", "--dry-run", "--no-compile"])
    assert status == 0, err


def test_missing_mpremote_is_a_clear_error(monkeypatch, tmp_path):
    monkeypatch.setenv("ROBBIT_MPREMOTE", "/nonexistent/mpremote")
    status, out, err = run_cli(["deploy", "--port", "/dev/ttyACM0", "--staging", str(tmp_path)])
    assert status == 1 and "ROBBIT_MPREMOTE" in err and "pip install mpremote" in err
    assert not (tmp_path / "firmware").exists()  # checked before compiling anything
    monkeypatch.delenv("ROBBIT_MPREMOTE")
    with pytest.raises(D.DeployError, match="mpremote not found.*lab"):
        D.find_mpremote(search_path="", fallback_dirs=[])


def test_port_is_required_for_a_real_deploy():
    status, out, err = run_cli(["deploy"])
    assert status == 2 and "--port is required" in err


# -- a fake mpremote on PATH ---------------------------------------------------------------

BOOT_CONFIG = {"brake": {"ready_timeout_us": 30000, "ready_ping_after_us": 10000}, "board": {"uart_id": 3}}


def test_deploy_runs_the_mpremote_commands(fake_mpremote, tmp_path):
    board, log = fake_mpremote
    cfg = tmp_path / "cfg.json"
    cfg.write_text(json.dumps(BOOT_CONFIG))
    staging = tmp_path / "staging"
    status, out, err = run_cli(["deploy", "--port", "/dev/ttyACM7", "--config", str(cfg), "--staging", str(staging)])
    assert status == 0, err
    cl = calls(log)
    assert all(c[:2] == ["connect", "/dev/ttyACM7"] for c in cl)
    assert cl[0][2] == "exec" and cl[0][3] == B.PROBE_CODE  # the board is asked first
    assert cl[1][2] == "exec" and cl[1][3] == D.CLEAN_CODE
    assert cl[2][2:] == ["fs", "mkdir", ":firmware", ":firmware/board", ":firmware/brake", ":firmware/epos2"]
    cps = cl[3:-1]
    assert all(c[2:4] == ["fs", "cp"] for c in cps)
    assert [c[-1] for c in cps] == [":main.py", ":robbit.json", ":firmware/", ":firmware/board/",
                                    ":firmware/brake/", ":firmware/epos2/"]
    assert cl[-1][2:] == ["soft-reset"]
    # every planned file was copied, from the staging folder, to its board path
    rows = plan_rows(out)
    copied = sorted(c[-1][1:] + (os.path.basename(src) if c[-1].endswith("/") else "")
                    for c in cps for src in c[4:-1])
    assert copied == sorted(r[1] for r in rows)
    assert all(src.startswith(str(staging)) for c in cps for src in c[4:-1])
    assert board_files(board) == sorted(r[1] for r in rows)
    assert "firmware/controller.py" not in board_files(board)  # the stale source is gone
    assert "firmware/board/relay.mpy" not in board_files(board)
    assert json.loads((board / "robbit.json").read_text()) == BOOT_CONFIG
    assert "deployed %d files to /dev/ttyACM7" % len(rows) in out
    assert "board on /dev/ttyACM7: MicroPython 1.29.0 (.mpy v6.3), big_board, heap 1048576 bytes" in out


def test_hard_reset_and_no_reset(fake_mpremote, tmp_path):
    board, log = fake_mpremote
    assert run_cli(["deploy", "--port", "p", "--reset", "hard", "--no-compile", "--staging", str(tmp_path / "a")])[0] == 0
    assert calls(log)[-1][2:] == ["reset"]
    log.write_text("")
    assert run_cli(["deploy", "--port", "p", "--reset", "none", "--no-compile", "--staging", str(tmp_path / "b")])[0] == 0
    assert calls(log)[-1][2:4] == ["fs", "cp"]


def test_failing_mpremote_step_is_reported(fake_mpremote, monkeypatch, tmp_path):
    board, log = fake_mpremote
    monkeypatch.setenv("FAKE_MPREMOTE_FAIL_CP", "1")
    status, out, err = run_cli(["deploy", "--port", "/dev/ttyACM0", "--staging", str(tmp_path / "s")])
    assert status == 1 and "mpremote fs cp failed (status 1): cp: device busy" in err
    assert not any(c[2:] == ["soft-reset"] for c in calls(log))


# -- the deployed image boots in a real MicroPython ------------------------------------------

BOOT_MJS = r"""
import fs from "node:fs";
import path from "node:path";
const [pkg, code, ...roots] = process.argv.slice(2);
const { loadMicroPython } = await import(pkg);
let out = "";
const mp = await loadMicroPython({ heapsize: 1 << 20, linebuffer: true,
  stdout: (t) => { out += t + "\n"; }, stderr: (t) => { out += t + "\n"; } });
function copy(src, dest) {
  for (const ent of fs.readdirSync(src, { withFileTypes: true })) {
    const s = path.join(src, ent.name), d = dest + "/" + ent.name;
    if (ent.isDirectory()) { mp.FS.mkdirTree(d); copy(s, d); }
    else mp.FS.writeFile(d, new Uint8Array(fs.readFileSync(s)));
  }
}
for (const r of roots) copy(r, "");
let status = 0;
try { mp.runPython(code); } catch (e) { out += "EXC " + e.message + "\n"; status = 1; }
process.stdout.write(out);
process.exit(status);
"""

FAKE_PERIPHERALS = {
    "pyb.py": '''
        class CAN:
            NORMAL = 1
            MASK16 = 0
            BUS_OFF = 4
            sent = []
            def __init__(self, bus):
                self.bus = bus
            def init(self, mode, baudrate=0, auto_restart=False):
                print("CAN init", self.bus, mode, baudrate)
            def setfilter(self, bank, mode, fifo, params):
                pass
            def rxcallback(self, fifo, fun):
                print("CAN rxcallback", fifo)
            def any(self, fifo):
                return 0
            def state(self):
                return 1
            def info(self, lst):
                lst[5] = 0
                return lst
            def send(self, data, can_id, timeout=0):
                CAN.sent.append((can_id, bytes(data)))
    ''',
    "machine.py": '''
        class UART:
            written = bytearray()
            def __init__(self, uart_id, baudrate):
                print("UART", uart_id, baudrate)
            def init(self, baudrate, bits=8, parity=None, stop=1, timeout=0, timeout_char=0):
                pass
            def any(self):
                return 0
            def readinto(self, buf):
                return 0
            def write(self, buf):
                UART.written.extend(buf)
                return len(buf)
        class Pin:
            IN = 0
            PULL_UP = 1
            PULL_DOWN = 2
            def __init__(self, name, mode, pull):
                pass
            def value(self):
                return 1
    ''',
}

BOOT_CODE = """
import sys
sys.path.insert(0, '/')
import os
assert 'controller.py' not in os.listdir('/firmware')
exec(open('/main.py').read())
import pyb, machine
print("SENT", " ".join("%X:%s" % (i, "".join("%02x" % b for b in d)) for i, d in pyb.CAN.sent))
print("UART_BYTES", len(machine.UART.written))
import firmware.board.main as m
print("FROM", m.__file__)
"""


def test_deployed_image_boots_in_micropython(fake_mpremote, tmp_path):
    need_micropython()
    board, log = fake_mpremote
    cfg = tmp_path / "cfg.json"
    cfg.write_text(json.dumps(BOOT_CONFIG))
    assert run_cli(["deploy", "--port", "p", "--config", str(cfg), "--staging", str(tmp_path / "s")])[0] == 0
    periph = tmp_path / "periph"
    periph.mkdir()
    for name, text in FAKE_PERIPHERALS.items():
        (periph / name).write_text(textwrap.dedent(text))
    script = tmp_path / "boot.mjs"
    script.write_text(BOOT_MJS)
    r = subprocess.run([mp.find_node(), str(script), str(mp.PACKAGE_MJS), BOOT_CODE, str(board), str(periph)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    lines = r.stdout.splitlines()
    assert "CAN init 1 1 1000000" in lines  # no machine.CAN on this fake board: pyb.CAN
    assert "CAN rxcallback 0" in lines  # the receive-overflow counter is wired
    assert "UART 3 115200" in lines  # the board section of the deployed robbit.json
    outcome = [l for l in lines if l.startswith("robbit: ")]
    assert len(outcome) == 1 and "start-up failed" in outcome[0] and "brake board not ready" in outcome[0]
    assert "safe state sent" in outcome[0]
    fields = dict(l.split(" ", 1) for l in lines if " " in l)
    # safe: disable voltage, 0 mA, SYNC, our heartbeat (on by default; not yet consumed)
    assert fields["SENT"].split() == ["201:00000000", "80:", "77F:05"]
    assert int(fields["UART_BYTES"]) > 0  # pings to the brake board that never answered
    assert fields["FROM"].endswith("main.mpy")

