"""Every injectable fault, in the lock-step HIL: the safe state within the fault's
bound, no unhandled exception, the recording readable, and a run that resumes after an
explicit reset where the fault is transient. The test writes the matrix table that the
README shows (docs/fault_matrix.md) and its data (docs/fault_matrix.json)."""

import os

import pytest

from hil.fault_matrix import markdown_table, run_matrix, write_matrix
from hil.faults import FAULTS

DOCS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "docs")


@pytest.fixture(scope="module")
def matrix(tmp_path_factory):
    rows = run_matrix(str(tmp_path_factory.mktemp("matrix")))
    write_matrix(rows, os.path.join(DOCS, "fault_matrix.md"), os.path.join(DOCS, "fault_matrix.json"))
    return rows


def test_the_matrix_covers_every_fault(matrix):
    assert [r["fault"] for r in matrix] == sorted(FAULTS)
    required = {"can_drop", "can_delay", "can_duplicate", "can_corrupt", "bus_off", "drive_emcy", "drive_reboot",
                "heartbeat_loss", "sdo_abort_startup", "serial_garbage", "serial_vanish", "brake_no_ack",
                "servo_stall", "encoder_stuck", "encoder_jump", "flywheel_overspeed", "brake_host_silent"}
    assert required <= set(FAULTS)


@pytest.mark.parametrize("name", sorted(FAULTS))
def test_fault_row_passes(matrix, name):
    row = next(r for r in matrix if r["fault"] == name)
    assert row["verdict"] == "pass", "%s: %s (%s)" % (name, row["verdict"], row["recording_detail"])


def test_faults_reach_safe_state_within_their_bound(matrix):
    for r in matrix:
        if r["expect"] == "fault":
            assert r["detection_ms"] is not None and r["detection_ms"] >= 0, r
            assert r["safe_ms"] <= r["bound_ms"], r


def test_table_lists_every_row(matrix):
    table = markdown_table(matrix)
    for r in matrix:
        assert "| %s |" % r["fault"] in table
    assert "BROKEN" not in table


def test_the_board_released_on_its_own_when_the_host_fell_silent(matrix):
    """From the recording: the block left the gap no sooner than the board's watchdog
    timeout after the host's last byte, and within its bound."""
    row = next(r for r in matrix if r["fault"] == "brake_host_silent")
    rel = row["board_release"]
    assert rel is not None and rel["host_timeout_ms"] == 500.0, row
    assert 500.0 <= rel["release_ms"] <= rel["release_bound_ms"], rel
    assert "brake_host_silent: the board's own watchdog released" in markdown_table(matrix)


def test_a_board_without_its_watchdog_fails_the_host_silent_row(tmp_path, monkeypatch):
    """The verdict really rests on the board's release: with the twin's watchdog off
    (host_timeout_us 0, set on the board as the fault starts; the emulator may run
    compiled, sim_plant.accel) the block stays in the gap and the row fails."""
    from hil import faults

    class NoWatchdog(faults.BrakeHostSilent):
        def start(self, rig):
            rig.brake_emu.core.host_timeout_us = 0

    monkeypatch.setitem(faults.FAULTS, "brake_host_silent", NoWatchdog)
    rows = run_matrix(str(tmp_path), names=["brake_host_silent"])
    assert rows[0]["board_release"]["release_ms"] is None
    assert rows[0]["verdict"] != "pass", rows[0]


def test_the_release_judge_wants_the_watchdog_neither_early_nor_late():
    from hil.fault_matrix import judge_release

    rel = {"cut_ms": 17.0, "host_timeout_ms": 500.0, "release_bound_ms": 681.4}
    assert judge_release(dict(rel, release_ms=672.0)) == "pass"
    assert "expected 500.0..681.4" in judge_release(dict(rel, release_ms=300.0))  # something got through
    assert "expected" in judge_release(dict(rel, release_ms=700.0))
    assert "never released" in judge_release(dict(rel, release_ms=None))
    assert "never cut off" in judge_release(None)
