"""``robbit hil --runtime mcu``: the board's whole firmware inside MicroPython on an
emulated Cortex-M (QEMU, hil/board_run.py with host/mcu_runtime.McuSession) records the
same CAN log, brake link log, ticks, plant and hops as ``--runtime board`` byte for
byte; the events and the summary differ only in the runtime's label and the emulated
board's tick and heap figures. Short runs keep it to seconds; a missing qemu or image
skips locally and fails under CI=true."""

from __future__ import annotations

import json
import os

import pytest

from robbit.cli import main
from tests.support.need import need_mcu
from tests.test_json_keys import problems_of

DURATION = "0.4"  # s of hopping after start-up and commissioning: one hop
LOGS = ("can.log", "brake_link.log", "ticks.csv", "plant.csv", "hops.csv")
MCU_KEYS = ("board_tick_instructions_p50", "board_tick_instructions_p99", "board_tick_instructions_max",
            "board_cycles_per_instruction", "board_tick_projected_p99_ms", "board_heap_free_at_boot_bytes",
            "board_heap_after_start_bytes", "board_heap_peak_bytes")


def _run(tmp_path, capsys, *argv: str) -> str:
    out = tmp_path / argv[0]
    rc = main(["hil", "--no-plots", "--json", "--duration-s", DURATION, "--out", str(out), "--runtime", *argv])
    assert rc in (0, 6), rc
    return json.loads(capsys.readouterr().out)["folder"]


def _read(folder: str, name: str) -> bytes:
    with open(os.path.join(folder, name), "rb") as f:
        return f.read()


def _compare(board: str, mcu: str) -> dict:
    """Each log byte for byte; events and summary up to the label; the mcu summary."""
    for name in LOGS:
        assert _read(board, name) == _read(mcu, name), name
    assert _read(board, "events.jsonl").replace(b'"runtime": "board"', b'"runtime": "mcu"') == \
        _read(mcu, "events.jsonl")
    a, b = (json.loads(_read(f, "summary.json")) for f in (board, mcu))
    assert (a.pop("runtime"), b.pop("runtime")) == ("board", "mcu")
    assert not problems_of(b, "mcu summary.json")  # every key with its unit (tests/test_json_keys.py)
    figures = {k: b.pop(k) for k in MCU_KEYS}
    assert a == b
    return figures


@pytest.mark.parametrize("machine", ["mps2-an385"])
def test_mcu_run_records_what_the_board_run_records(tmp_path, capsys, machine):
    need_mcu(machine)
    board = _run(tmp_path, capsys, "board")
    mcu = _run(tmp_path, capsys, "mcu", "--mcu", machine)
    f = _compare(board, mcu)
    with open(os.path.join(mcu, "summary.json")) as fh:
        assert json.load(fh)["hops"] == 1
    # hundreds of thousands of instructions per tick (issue 27), a projection at 1.5 cycles each
    assert 100_000 < f["board_tick_instructions_p50"] <= f["board_tick_instructions_p99"] \
        <= f["board_tick_instructions_max"]
    assert f["board_cycles_per_instruction"] == 1.5
    assert f["board_tick_projected_p99_ms"] == pytest.approx(f["board_tick_instructions_p99"] * 1.5 / 168e3, abs=1e-3)
    assert 100_000 < f["board_heap_free_at_boot_bytes"] < 200_000
    assert 0 < f["board_heap_after_start_bytes"] <= f["board_heap_peak_bytes"] < f["board_heap_free_at_boot_bytes"]


def test_mcu_run_reboots_the_board_after_a_fault_as_the_board_run_does(tmp_path):
    """A drive EMCY: the controller's fault ends the board's run, the operator's reset
    boots it again (a second firmware instance in the same emulated board)."""
    need_mcu()
    from hil.board_run import run_board_lockstep
    from hil.scenario import Scenario

    folders = {}
    for runtime in ("board", "mcu"):
        sc = Scenario(duration_s=0.5, faults=("drive_emcy",), fault_at_s=0.1, runtime=runtime)
        folders[runtime], summary = run_board_lockstep(sc, folder=str(tmp_path / runtime))
    assert summary["boots"] == 2
    _compare(folders["board"], folders["mcu"])


def test_missing_image_is_one_line_and_no_run_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("ROBBIT_MCU_IMAGES", str(tmp_path / "none"))
    rc = main(["hil", "--no-plots", "--runtime", "mcu", "--duration-s", "0.1", "--out", str(tmp_path / "runs")])
    err = capsys.readouterr().err
    assert rc == 1 and "--runtime mcu needs qemu-system-arm and the MicroPython image" in err
    assert str(tmp_path / "none") in err or "qemu-system-arm" in err
    assert not (tmp_path / "runs").exists()
