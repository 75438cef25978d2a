"""`robbit rig` + the interactive `robbit run`, used as a person would: in a real
terminal (tmux), typing at the arm prompt, reading the screen, pressing Ctrl-C.

The run's outcome on this shared, loaded machine may be a clean run or a timing fault
(stale measurement, overrun); what is checked is that every outcome is told on the
screen and in the exit status (0 no fault, 6 a fault, 5 not armed, 130 Ctrl-C), that
the recording folder is named, and that the rig stops on Ctrl-C.
"""

import json
import os
import re
import subprocess
import sys
import time

from tests.support.tmux import ROOT, term  # noqa: F401 (term: the fixture)


def _robbit(*args):
    return " ".join([sys.executable, "-m", "robbit"] + list(args))


def test_rehearsal_rig_with_the_interactive_run_in_a_terminal(term, tmp_path):
    cfg = tmp_path / "rig.toml"
    runs = tmp_path / "runs"
    term.start("rig", "cd %s && %s" % (ROOT, _robbit("rig", "--write-config", str(cfg), "--duration-s", "1.5",
                                                        "--record", str(runs))))
    _, text = term.wait_for("rig", r"rig ready", 120)
    assert cfg.exists()
    run = _robbit("run", "--config", str(cfg))
    from robbit.commands.next_step import commands_in

    assert commands_in(text) == [["run", "--config", str(cfg)]]  # what to type in the other terminal

    # 1. not armed: nothing driven, exit 5
    term.start("ctl", "cd %s && %s; echo EXIT=$?" % (ROOT, run))
    term.wait_for("ctl", r"Type 'arm' to apply motor torque T = 0\.160 Nm:", 120)
    term.keys("ctl", "no", "Enter")
    _, text = term.wait_for("ctl", r"EXIT=(\d+)", 30)
    assert "not armed; nothing was driven" in text
    assert "EXIT=5" in text
    assert commands_in(text) == [["run", "--config", str(cfg)]]  # again

    # 2. armed: the live status line, then the outcome, the folder and what to do next
    term.clear("ctl")
    term.keys("ctl", "%s; echo EXIT=$?" % run, "Enter")
    term.wait_for("ctl", r"Type 'arm'", 120)
    term.keys("ctl", "arm", "Enter")
    m, text = term.wait_for("ctl", r"EXIT=(\d+)", 60)
    status = int(m.group(1))
    folder = re.search(r"recording: (\S+)", text)
    assert folder, text
    assert re.search(r"t +\d+\.\d\d s +\S+ +flywheel +-?\d+\.\d rad/s", text), "no live status line:\n" + text
    faults = re.search(r"faults: ([^,]+(?:, [^,]+)*), ran", text).group(1)
    if faults == "none":
        assert status == 0, text
    else:
        assert status == 6, text  # a run that ended in a fault says so in its exit status
    assert "next: robbit report %s" % folder.group(1) in text
    with open(os.path.join(folder.group(1), "summary.json")) as f:
        summary = json.load(f)
    assert summary["kind"] == "lab"
    assert bool(summary["faults"]) == (status == 6)

    # 3. Ctrl-C during the run: made safe, folder named, exit 130
    term.clear("ctl")
    term.keys("ctl", "%s --duration-s 30; echo EXIT=$?" % run, "Enter")
    term.wait_for("ctl", r"Type 'arm'", 120)
    term.keys("ctl", "arm", "Enter")
    term.wait_for("ctl", r"running 30\.0 s", 30)
    time.sleep(1.0)
    term.keys("ctl", "C-c")
    _, text = term.wait_for("ctl", r"EXIT=(\d+)", 30)
    assert "EXIT=130" in text and "interrupted (SIGINT); the robot was made safe" in text, text
    assert "recording: " in text
    assert _line_before_exit(text).startswith("next: robbit report "), text  # the last line: what to do next

    # 4. Ctrl-C at the arm prompt: the message on a line of its own, not after the ^C
    term.keys("ctl", "clear", "Enter")
    term.keys("ctl", "%s; echo EXIT=$?" % run, "Enter")
    term.wait_for("ctl", r"Type 'arm'", 120)
    term.keys("ctl", "C-c")
    _, text = term.wait_for("ctl", r"EXIT=(\d+)", 30)
    assert "EXIT=130" in text, text
    assert re.search(r"^robbit run: interrupted", text, re.M) and not re.search(r"Nm: \S*robbit run", text), text

    # the rig stops on Ctrl-C
    term.keys("rig", "C-c")
    _, text = term.wait_for("rig", r"rig stopped \(Ctrl-C\)", 20)
    assert "torque: the controller commands torque" in text


def _line_before_exit(text):
    """The last line the command printed: the one before the last ``EXIT=`` (blank lines
    skipped)."""
    lines = [ln for ln in text.splitlines() if ln.strip()]
    last_exit = max(i for i, ln in enumerate(lines) if ln.startswith("EXIT="))
    return lines[last_exit - 1]


def _drive_faults(cfg):
    """`robbit epos2 --config rig.toml faults`, as the person types it after a run."""
    r = subprocess.run([sys.executable, "-m", "robbit", "epos2", "--config", str(cfg), "faults"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    return r.returncode, r.stdout + r.stderr


def test_three_runs_in_a_row_leave_the_drive_clean_and_a_fault_is_named_on_screen(term, tmp_path):
    """Not armed, ended by an injected fault, ended by Ctrl-C: the drive's error history
    read after each has no heartbeat error (issue 23); the fault is named, with its
    cause, on the live line while it happens; then the stopped rig's configuration fails
    with one line."""
    cfg = tmp_path / "rig.toml"
    term.start("rig", "cd %s && %s" % (ROOT, _robbit("rig", "--write-config", str(cfg), "--duration-s", "3",
                                                        "--record", str(tmp_path / "runs"), "--fault",
                                                        "brake_no_ack", "--fault-at-s", "0.4")))
    term.wait_for("rig", r"rig ready", 120)
    run = _robbit("run", "--config", str(cfg))

    def after(status_pattern, keys=None, wait=None):
        term.clear("ctl")
        term.keys("ctl", "%s; echo EXIT=$?" % run, "Enter")
        term.wait_for("ctl", r"Type 'arm'", 120)
        term.keys("ctl", keys or "arm", "Enter")
        if wait:
            term.wait_for("ctl", wait[0], 30)
            time.sleep(wait[1])
            term.keys("ctl", "C-c")
        m, text = term.wait_for("ctl", r"EXIT=(\d+)", 60)
        rc, faults = _drive_faults(cfg)
        assert rc == 0, faults
        assert "0x8130" not in faults and "HEARTBEAT" not in faults.upper(), faults
        return m.group(1), text

    term.start("ctl", "cd %s" % ROOT)
    status, text = after(None, keys="no")
    assert status == "5" and "not armed" in text
    status, text = after(None)  # the brake stops acknowledging 0.4 s after the first torque
    assert status == "6", text
    live = re.search(r"FAULT brake link: ([a-z]+(?: [a-z]+)*)", text)
    assert live, text
    assert "the run ended in a fault at" in text and "faults: brake link: %s" % live.group(1) in text
    status, text = after(None, wait=(r"running 3\.0 s", 1.0))
    assert status == "130" and "interrupted (SIGINT)" in text, text

    term.keys("rig", "C-c")
    term.wait_for("rig", r"rig stopped \(Ctrl-C\)", 20)
    term.clear("ctl")
    term.keys("ctl", "%s; echo EXIT=$?" % run, "Enter")
    _, text = term.wait_for("ctl", r"EXIT=(\d+)", 60)
    assert "EXIT=3" in text and re.search(r"robbit run: no CAN adapter answers on \S+ \(no such device\): "
                                          r"is the rig running\? robbit rig", text), text


def test_a_stale_rig_configuration_writes_nothing_into_the_terminals_that_got_its_ptys(term, tmp_path):
    """The rig stopped; two terminal windows opened since hold ptys its rig.toml could
    name (the copy names them: the kernel need not hand out the same numbers again).
    `robbit run` on it says one line and exits 3; neither window gets a byte."""
    import tomllib

    from hil.wall_devices import write_lab_toml

    cfg = tmp_path / "rig.toml"
    term.start("rig", "cd %s && %s" % (ROOT, _robbit("rig", "--write-config", str(cfg), "--duration-s", "1",
                                                        "--record", str(tmp_path / "runs"))))
    term.wait_for("rig", r"rig ready", 120)
    with open(cfg, "rb") as f:
        stale = tomllib.load(f)
    term.keys("rig", "C-c")
    term.wait_for("rig", r"rig stopped \(Ctrl-C\)", 20)

    for name in ("win1", "win2"):
        term.shell(name)
        term.wait_for(name, r"(?m)^\S+[$#] *$", 20)
    can_tty, brake_tty = term.tty("win1"), term.tty("win2")
    assert can_tty.startswith("/dev/pts/") and brake_tty.startswith("/dev/pts/"), (can_tty, brake_tty)
    before = {name: term.screen(name) for name in ("win1", "win2")}
    assert all(len(text.split()) == 1 for text in before.values()), before  # a prompt and nothing else

    def run(name, can_section):
        path = tmp_path / name
        write_lab_toml(str(path), dict(stale, can=dict(stale["can"], **can_section),
                                       brake=dict(stale["brake"], port=brake_tty)))
        term.clear("ctl")
        term.keys("ctl", "%s --yes; echo EXIT=$?" % _robbit("run", "--config", str(path)), "Enter")
        _, text = term.wait_for("ctl", r"EXIT=(\d+)", 60)
        return [line for line in text.splitlines() if line.strip()], text

    term.start("ctl", "cd %s" % ROOT)
    # the CAN adapter's pty is asked first: refused, the brake's not even looked at
    lines, text = run("stale.toml", {"channel": can_tty})
    assert "EXIT=3" in text, text
    said = [line for line in lines if line.startswith("robbit run:")]
    assert len(said) == 1 and re.fullmatch(r"robbit run: no CAN adapter answers on %s \(it is a terminal, of bash "
                                           r"pid \d+; nothing was written to it\): is the rig running\? robbit rig"
                                           % re.escape(can_tty), said[0]), text
    # a CAN bus that is there (virtual): then the brake's pty is refused
    lines, text = run("stale-brake.toml", {"interface": "virtual", "channel": "stale-%d" % os.getpid()})
    assert "EXIT=3" in text, text
    said = [line for line in lines if line.startswith("robbit run:")]
    assert len(said) == 1 and said[0].startswith("robbit run: no brake board on %s (it is a terminal" % brake_tty)
    assert said[0].endswith("is the rig running? robbit rig"), text

    time.sleep(0.5)
    after = {name: term.screen(name) for name in ("win1", "win2")}
    assert after == before  # nothing was written into either terminal
