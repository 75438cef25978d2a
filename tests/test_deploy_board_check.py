"""``robbit deploy`` asks the board before it writes anything (host/board_probe.py): a
missing board, another MicroPython release or .mpy format, too small a heap or a full
file system is one clear line and nothing is written; the dry run names the board
firmware and memory needed; the probe runs in the pinned MicroPython. Uses the fake
mpremote of tests/support/deploy.py (the deploy tests' seam);
tests/test_deploy_mpremote.py runs the real one."""

from host import board_probe as B
from host import deploy as D
from host import micropython_runtime as mp
from tests.support.deploy import FIRMWARE, board_files, calls, plan_rows, run_cli
from tests.support.need import need_micropython


def _refused(fake_mpremote, tmp_path, monkeypatch, env, words, status_wanted=1):
    board, log = fake_mpremote
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    before = board_files(board)
    status, out, err = run_cli(["deploy", "--port", "/dev/ttyACM7", "--staging", str(tmp_path / "s")])
    assert status == status_wanted, out + err
    if status_wanted == 3:  # no board: one line, not the file table first
        assert out == "", out
    assert err.startswith("robbit deploy: ") and err.count("\n") == 1, err  # one line, no traceback
    for w in words:
        assert w in err, err
    assert len(calls(log)) == 1 and calls(log)[0][3] == B.PROBE_CODE  # only the probe ran
    assert board_files(board) == before  # nothing written, nothing removed
    return err


def test_missing_board_is_refused_before_writing(fake_mpremote, tmp_path, monkeypatch):
    _refused(fake_mpremote, tmp_path, monkeypatch, {"FAKE_MPREMOTE_NO_BOARD": "1"},
             ["no MicroPython board on /dev/ttyACM7", "failed to access /dev/ttyACM7", "`mpremote devs`"],
             status_wanted=3)  # README: 3, a device could not be opened (issue 28, item 13)


def test_the_devs_hint_is_what_the_user_can_type(tmp_path, monkeypatch):
    """Regression (issue 28, item 13): the hint said `mpremote devs`, not on PATH when the
    README's .venv/bin/robbit runs without an activated venv."""
    tool = tmp_path / "venv" / "bin" / "mpremote"
    tool.parent.mkdir(parents=True)
    tool.write_text("#!/bin/sh\nexit 1\n")
    tool.chmod(0o755)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("PATH", "/nonexistent")
    assert D.command_text(str(tool)) == "venv/bin/mpremote"
    try:
        B.probe_board("/dev/ttyACM7", str(tool))
    except B.BoardCheckError as e:
        assert "`venv/bin/mpremote devs`" in str(e)
    else:
        raise AssertionError("no board must be refused")
    monkeypatch.setenv("PATH", str(tool.parent))
    assert D.command_text(str(tool)) == "mpremote"


def test_another_micropython_is_refused_and_the_firmware_to_install_named(fake_mpremote, tmp_path, monkeypatch):
    probe = "ROBBIT-PROBE micropython 1 22 2 518 102400 90000 2000000 512 0 pyboard"  # _mpy 0x206
    _refused(fake_mpremote, tmp_path, monkeypatch, {"FAKE_BOARD_PROBE": probe},
             ["MicroPython 1.22.2 (.mpy v6.2)", "built for MicroPython 1.29 (.mpy v6.3)", "PYBV11", "v1.29.x"])


def test_same_release_with_another_mpy_format_is_refused(fake_mpremote, tmp_path, monkeypatch):
    probe = "ROBBIT-PROBE micropython 1 29 0 518 102400 90000 2000000 512 0 custom"
    _refused(fake_mpremote, tmp_path, monkeypatch, {"FAKE_BOARD_PROBE": probe}, [".mpy v6.2", ".mpy v6.3"])


def test_not_micropython_is_refused(fake_mpremote, tmp_path, monkeypatch):
    probe = "ROBBIT-PROBE circuitpython 9 0 0 0 102400 90000 2000000 512 0 feather"
    _refused(fake_mpremote, tmp_path, monkeypatch, {"FAKE_BOARD_PROBE": probe}, ["circuitpython, not MicroPython"])


def test_too_little_heap_is_refused(fake_mpremote, tmp_path, monkeypatch):
    probe = "ROBBIT-PROBE micropython 1 29 0 774 65536 60000 2000000 512 0 small"
    _refused(fake_mpremote, tmp_path, monkeypatch, {"FAKE_BOARD_PROBE": probe},
             ["65536-byte heap", "at least %d bytes" % B.MIN_HEAP_BYTES])


def test_a_pyboard_is_refused_for_the_tick_with_the_measured_figures(fake_mpremote, tmp_path, monkeypatch):
    """A pyboard v1.1 (~100 KB heap, 168 MHz): its heap cannot hold the firmware's heap
    after start-up within 60 %; with the heap of a bigger board, its clock is too slow."""
    from host import mcu_budget as MB

    probe = "ROBBIT-PROBE micropython 1 29 0 774 102400 90000 2000000 512 0 pyboard_stm32f405 168000000"
    _refused(fake_mpremote, tmp_path, monkeypatch, {"FAKE_BOARD_PROBE": probe},
             ["90000 bytes of free heap", "%d bytes (measured on an emulated Cortex-M" % MB.MEASURED_HEAP_AFTER_START_BYTES,
              "%d bytes needed" % MB.heap_needed_bytes()])
    fake_mpremote.log.write_text("")
    probe = "ROBBIT-PROBE micropython 1 29 0 774 1048576 1000000 2000000 512 0 slow_big 168000000"
    err = _refused(fake_mpremote, tmp_path, monkeypatch, {"FAKE_BOARD_PROBE": probe},
                   ["CPU runs at 168 MHz", "%d instructions at p99" % MB.MEASURED_TICK_INSTRUCTIONS_P99,
                    "at 1.5 cycles per instruction"])
    need = int(err.split("): ")[1].split(" MHz needed")[0])
    assert 168 < need == -(-MB.clock_needed_hz(MB.MEASURED_TICK_INSTRUCTIONS_P99) // 1_000_000)


def test_a_board_that_does_not_report_its_clock_is_checked_on_its_heap_only():
    info = B.parse_probe("ROBBIT-PROBE micropython 1 29 0 774 1048576 1000000 2000000 512 0 no_freq")
    assert info is not None and info.freq_hz == 0 and info.machine == "no_freq"
    assert B.tick_budget_refusal(info) is None
    assert "free heap" in B.tick_budget_refusal(info._replace(heap_free=100_000))


def test_too_little_flash_is_refused(fake_mpremote, tmp_path, monkeypatch):
    probe = "ROBBIT-PROBE micropython 1 29 0 774 1048576 1000000 20000 512 1000 full"
    err = _refused(fake_mpremote, tmp_path, monkeypatch, {"FAKE_BOARD_PROBE": probe},
                   ["20000 bytes free (1000 more once the old firmware is removed)", "mpremote fs rm"])
    need = int(err.split("the firmware needs ")[1].split(":")[0])
    assert need > 21000


def test_arch_bits_of_the_board_mpy_value_do_not_matter(fake_mpremote, tmp_path, monkeypatch):
    board, log = fake_mpremote
    monkeypatch.setenv("FAKE_BOARD_PROBE", "ROBBIT-PROBE micropython 1 29 1 %d 1048576 1000000 2000000 512 0 big"
                       % (774 | (6 << 10)))  # _mpy of an armv7emsp build: native arch in bits 10+
    assert run_cli(["deploy", "--port", "p", "--staging", str(tmp_path / "s")])[0] == 0


def test_dry_run_names_the_board_firmware_and_memory_needed(tmp_path):
    status, out, err = run_cli(["deploy", "--dry-run", "--staging", str(tmp_path / "s")])
    assert status == 0, err
    assert "board firmware needed: MicroPython 1.29.x (sys.implementation), .mpy v6.3" in out
    assert "PYBV11" in out and "heap >= %d bytes" % B.MIN_HEAP_BYTES in out
    assert "board needed for the 1 kHz tick: free heap >= " in out and " MHz (at 1.5 cycles per instruction" in out
    total = sum(r[2] for r in plan_rows(out))
    assert "file system >= %d bytes free" % total in out


def test_the_probe_runs_in_the_pinned_micropython_and_parses():
    need_micropython()
    r = mp.run_script(B.PROBE_CODE, check=True)
    info = B.parse_probe(r.stdout)
    assert info is not None, r.stdout
    assert info.name == "micropython" and info.version[:2] == (1, 29) and info.mpy & 0x3FF == 0x306
    assert info.heap_total >= info.heap_free > 0
    # the interpreter's "/" holds the mounted firmware/ tree: the probe sums it as a deploy would replace it
    mounted = sum(p.stat().st_size for p in FIRMWARE.rglob("*") if p.suffix in (".py", ".mpy")
                  and "__pycache__" not in p.parts)
    assert info.firmware_bytes == mounted
    assert B.check_board(info, []) is info


def test_needed_bytes_rounds_files_and_folders_to_blocks():
    E = D.Entry
    entries = [E("a", "firmware/x.mpy", 10, "mpy", None), E("b", "firmware/board/y.mpy", 600, "mpy", None),
               E("c", "main.py", 1, "entry", None)]
    assert B.needed_bytes(entries, 512) == 512 + 1024 + 512 + 2 * 512
    assert B.needed_bytes(entries, 0) == 611
