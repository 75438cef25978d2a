"""What `robbit run` and `robbit hil --list-faults` print, read as a person reads the
terminal (issue 28, item 19): after an interrupted run the ``next:`` line is the last
one; a Ctrl-C at the arm prompt starts a new line; a pre-flight check with nothing to
add prints no ``(none)``; every fault's description is whole, wrapped to the terminal.
The session is a stand-in here: tests/test_lab_run.py and tests/test_rig_tmux.py run
the same paths against the emulated robot."""

from __future__ import annotations

import io
import sys
from contextlib import contextmanager
from types import SimpleNamespace

import pytest

from robbit.commands import run as run_cmd


def _lab():
    return SimpleNamespace(brake={"port": "/dev/ttyX", "ready_timeout_s": 3.0},
                           can={"node_id": 1, "interface": "virtual", "channel": "c"},
                           control=SimpleNamespace(motor_torque_Nm=0.16), run={"display_hz": 0})


class _Session:
    """LabSession's face as robbit run sees it: pre-flight passes, the run is stopped
    by SIGINT."""

    disarm_error = None

    def __init__(self, *args, **kwargs):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def preflight(self, test_brake=True):
        return [("brake READY", True, ""), ("drive commissioning", True, "done")]

    @contextmanager
    def keep_alive(self):
        yield

    def run(self, duration, on_tick=None, on_fault=None):
        return {"hops": 3, "faults": [], "stopped_by": "SIGINT", "period_error_p50_us": 5, "period_error_p99_us": 9}


def _screen(monkeypatch):
    """stdout and stderr into one buffer, in the order written, as on a terminal (set in
    the test itself: pytest's capture sets both streams again when the test starts)."""
    buf = io.StringIO()
    monkeypatch.setattr(sys, "stdout", buf)
    monkeypatch.setattr(sys, "stderr", buf)
    return buf


def _args(**kw):
    base = dict(config="lab.toml", yes=True, no_display=True, skip_brake_test=False, allow_unsupervised_drive=False,
                folder=None)
    base.update(kw)
    return SimpleNamespace(**base)


def test_after_an_interrupted_run_the_next_line_is_the_last(monkeypatch):
    import host.lab

    screen = _screen(monkeypatch)
    monkeypatch.setattr(host.lab, "LabSession", _Session)
    status = run_cmd._session(_args(), _lab(), 5.0, "/tmp/run-folder", None)
    assert status == 130
    lines = [ln for ln in screen.getvalue().splitlines() if ln.strip()]
    assert lines[-1].startswith("next: robbit report /tmp/run-folder"), lines
    assert any("interrupted (SIGINT); the robot was made safe" in ln for ln in lines[:-1]), lines


def test_ctrl_c_at_the_arm_prompt_starts_a_new_line(monkeypatch):
    screen = _screen(monkeypatch)

    def ctrl_c(prompt):
        screen.write(prompt + "^C")  # what the terminal shows: the prompt, then the echoed ^C
        raise KeyboardInterrupt

    monkeypatch.setattr("builtins.input", ctrl_c)
    with pytest.raises(KeyboardInterrupt):
        run_cmd._arm(_Session(), _args(yes=False), _lab(), "/tmp/run-folder")
    assert screen.getvalue().endswith("^C\n")


def test_a_check_with_nothing_to_add_has_no_detail():
    assert run_cmd.check_line("brake READY", True, "") == "  [ok] brake READY"
    assert run_cmd.check_line("brake READY", False, "not_ready") == "  [FAILED] brake READY (not_ready)"


def test_the_brake_checks_detail_is_empty_without_a_fault():
    from firmware.brake import codes
    from host.lab import _brake_fault

    brake = SimpleNamespace(fault=codes.FAULT_NONE, fault_name=lambda: codes.fault_name(codes.FAULT_NONE))
    assert _brake_fault(brake) == ""
    brake = SimpleNamespace(fault=codes.FAULT_NOT_READY, fault_name=lambda: codes.fault_name(codes.FAULT_NOT_READY))
    assert _brake_fault(brake) == codes.fault_name(codes.FAULT_NOT_READY)


@pytest.mark.parametrize("columns", [60, 80, 120])
def test_list_faults_wraps_each_whole_description(monkeypatch, capsys, columns):
    from hil.faults import FAULTS
    from robbit.commands.hil import _list_faults

    monkeypatch.setenv("COLUMNS", str(columns))
    assert _list_faults() == 0
    out = capsys.readouterr().out
    assert max(len(ln) for ln in out.splitlines()) <= columns
    text = " ".join(out.split())
    for name, fault in FAULTS.items():
        assert "%s %s" % (name, " ".join(fault.doc.split())) in text


def test_brake_host_silent_says_what_the_watchdog_does():
    from hil.faults import FAULTS

    assert FAULTS["brake_host_silent"].doc.endswith("the board's host watchdog must release the brake by itself")
