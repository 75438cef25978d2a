"""The board's whole firmware in the lock-step loop (hil/board_run.py): the board entry
point with controller, EPOS2 client (commissioning included), brake client and recorder
runs on CPython and inside the real MicroPython (WebAssembly under Node), and the CAN
log, the brake link log and the tick records are the same byte for byte: the default
run, another seed, an ellipse foot and every fault of the matrix. Short runs (1.2 s of
hopping) keep the file fast. Missing Node skips locally but fails under CI=true."""

import csv
import json
import os

import pytest

from firmware.states import FAULT
from hil.board_run import run_board_lockstep
from hil.faults import FAULTS
from hil.scenario import Scenario
from tests.support.need import need_micropython
from tests.support.runs import read_events

DURATION_S = 1.2
FAULT_DURATION_S = 1.0  # the fault runs: long enough for a brake command after the injection
FAULT_AT_S = 0.4
COMPARED = ("ticks.csv", "can.log", "brake_link.log", "plant.csv", "hops.csv")


def _bytes(folder, name):
    with open(os.path.join(folder, name), "rb") as f:
        return f.read()


def _pair(tmp_path, tag, **kw):
    """The same scenario with the board firmware on CPython and in MicroPython."""
    need_micropython()
    sc = dict(dict(duration_s=DURATION_S), **kw)
    out = {}
    for runtime in ("cpython", "micropython"):
        harness = []
        folder, summary = run_board_lockstep(Scenario(**sc), runtime, folder=str(tmp_path / (tag + "_" + runtime)),
                                             harness_out=harness)
        out[runtime] = (folder, summary, harness[0])
    return out


def assert_identical(runs):
    a, b = runs["cpython"][0], runs["micropython"][0]
    for name in COMPARED:
        assert _bytes(a, name) == _bytes(b, name), name
    assert runs["micropython"][1]["runtime"] == "micropython" and runs["cpython"][1]["runtime"] == "board"


@pytest.fixture(scope="module")
def default_pair(tmp_path_factory):
    return _pair(tmp_path_factory.mktemp("board"), "default")


def test_default_run_is_byte_identical_and_really_ran_in_micropython(default_pair):
    assert_identical(default_pair)
    folder, summary, harness = default_pair["micropython"]
    # the board commissioned the drive and hopped: Current Mode PDO traffic, brake commands
    assert summary["brake_commands"] >= 1 and summary["can_frames"] > 1000
    rows = list(csv.DictReader(open(os.path.join(folder, "ticks.csv"), newline="")))
    assert len(rows) == int(round(DURATION_S * 1000)) + 1
    assert {int(r["state"]) for r in rows} >= {1, 2}  # charged and braked
    # MicroPython measured its own allocations: none in a control tick after start-up
    assert len(harness.alloc_bytes) == len(rows) - 1  # the last step also ends the run
    assert max(harness.alloc_bytes) == 0, [(i, a) for i, a in enumerate(harness.alloc_bytes) if a]
    # on CPython nothing is measured (-1), so the figure really came from MicroPython
    assert set(default_pair["cpython"][2].alloc_bytes) == {-1}
    # the first CAN frame is the board's NMT reset, sent only after the brake's READY
    ready = [e for e in read_events(folder) if e["kind"] == "devices_ready"]
    assert len(ready) == 1
    with open(os.path.join(folder, "can.log"), encoding="utf-8") as f:
        sent = [line.split() for line in f if line.rstrip().endswith(" T")]
    with open(os.path.join(folder, "brake_link.log"), encoding="utf-8") as f:
        brake = [line.split() for line in f]
    assert sent[0][2] == "000#8101"  # NMT reset node 1: commissioning starts ...
    assert brake[0][1] == "rx" and float(sent[0][0].strip("()")) * 1e6 >= int(brake[0][0])  # ... after READY


def test_board_ends_in_the_safe_state(default_pair):
    folder = default_pair["micropython"][0]
    ended = [e for e in read_events(folder) if e["kind"] == "board_ended"]
    assert len(ended) == 1 and ended[0]["reason"] == "ticks done" and ended[0]["safe_state_sent"]


def test_another_seed_is_byte_identical_and_differs(default_pair, tmp_path):
    runs = _pair(tmp_path, "seed", seed=3)
    assert_identical(runs)
    assert _bytes(runs["cpython"][0], "plant.csv") != _bytes(default_pair["cpython"][0], "plant.csv")


def test_ellipse_foot_is_byte_identical(tmp_path):
    runs = _pair(tmp_path, "ellipse", shape="ellipse:0.22,0.18")
    assert_identical(runs)
    assert runs["cpython"][1]["shape"] == "ellipse:0.22,0.18"


@pytest.mark.parametrize("name", sorted(FAULTS))
def test_every_fault_is_byte_identical(tmp_path, name):
    runs = _pair(tmp_path, name, faults=(name,), fault_at_s=FAULT_AT_S, duration_s=FAULT_DURATION_S)
    assert_identical(runs)
    folder, summary, harness = runs["micropython"]
    kinds = [e["kind"] for e in read_events(folder)]
    if FAULTS[name].expect == "startup":
        assert "startup_failed" in kinds and summary["fault_injection"][0].get("recovered")
        assert not summary["fault_injection"][0]["torque_applied"]
    else:
        assert "inject" in kinds


@pytest.mark.parametrize("name", ["drive_emcy", "can_drop"])
def test_a_board_fault_ends_the_run_safe_and_the_reset_reboots_it(tmp_path, name):
    need_micropython()
    sc = Scenario(duration_s=1.6, faults=(name,), fault_at_s=FAULT_AT_S)
    folder, summary = run_board_lockstep(sc, "micropython", folder=str(tmp_path / name))
    ev = read_events(folder)
    faults = [e for e in ev if e["kind"] == "fault"]
    assert faults and faults[0]["fault"] in FAULTS[name].detect_names
    ended = [e for e in ev if e["kind"] == "board_ended"]
    assert ended[0]["reason"] == "controller fault" and ended[0]["safe_state_sent"]
    row = summary["fault_injection"][0]
    assert row["safe_ms"] is not None and row["safe_ms"] <= row["bound_ms"]
    assert summary["boots"] == 2 and [e["kind"] for e in ev].count("devices_ready") == 2


def test_a_controller_fault_record_reaches_the_tick_log(tmp_path):
    need_micropython()
    sc = Scenario(duration_s=0.8, faults=("drive_emcy",), fault_at_s=0.3, recover=False)
    folder, _ = run_board_lockstep(sc, "micropython", folder=str(tmp_path / "f"))
    rows = list(csv.DictReader(open(os.path.join(folder, "ticks.csv"), newline="")))
    assert int(rows[-1]["state"]) == FAULT  # the board's last record is the fault tick
    assert len(rows) < 800  # the board stopped ticking; the harness ran the devices on


def test_after_a_drive_fault_the_rebooted_board_commissions_and_hops_again(tmp_path):
    # the drive stays in FAULT across the board's reboot (nobody power-cycles it): the
    # new run's commissioning clears it, and a fault statusword read before that must
    # not fault the first control tick (firmware/board/main.py resets the measurement)
    sc = Scenario(duration_s=3.6, faults=("drive_emcy",), fault_at_s=FAULT_AT_S)
    folder, summary = run_board_lockstep(sc, "cpython", folder=str(tmp_path / "emcy"))
    row = summary["fault_injection"][0]
    assert row["detected"] == "drive fault" and row["recovered"], row
    assert summary["boots"] == 2 and summary["brake_commands"] >= 2
    faults = [e for e in read_events(folder) if e["kind"] == "fault"]
    assert len(faults) == 1  # the second boot ran without one


def test_bad_runtime_is_refused(tmp_path):
    with pytest.raises(ValueError, match="cpython, micropython or mcu"):
        run_board_lockstep(Scenario(duration_s=0.1), "pypy", folder=str(tmp_path / "x"))


def test_the_command_line_runs_the_board_firmware_in_micropython(tmp_path, capsys):
    need_micropython()
    from robbit.cli import main

    rc = main(["hil", "--runtime", "micropython", "--duration-s", "0.3", "--out", str(tmp_path), "--json",
               "--no-plots"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    doc = json.loads(out)
    assert doc["summary"]["runtime"] == "micropython" and doc["summary"]["firmware"] == "board"
    rows = list(csv.DictReader(open(os.path.join(doc["folder"], "ticks.csv"), newline="")))
    assert len(rows) == 301


def test_the_command_line_without_node_is_one_line(tmp_path, capsys, monkeypatch):
    from robbit.cli import main

    monkeypatch.setenv("ROBBIT_NODE", str(tmp_path / "no-node"))
    rc = main(["hil", "--runtime", "micropython", "--duration-s", "0.3", "--out", str(tmp_path / "runs"), "--no-plots"])
    out, err = capsys.readouterr()
    assert rc == 1 and err.count("\n") == 1 and "needs the pinned MicroPython" in err and "npm ci" in err
    assert not (tmp_path / "runs").exists()  # no empty run folder left behind


def test_with_the_brake_boards_real_avr_image_too(tmp_path):
    # the brake board's firmware image under simavr (--brake-board avr) instead of its
    # Python twin: the board firmware still gives the same bytes in both runtimes
    from tests.support.need import need_avr

    need_avr()
    runs = _pair(tmp_path, "avr", brake_board="avr", duration_s=0.8)
    assert_identical(runs)
    assert runs["micropython"][1]["brake_board"] == "avr"

