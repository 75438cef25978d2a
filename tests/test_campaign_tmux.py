"""`robbit campaign` on the rehearsal rig, used as a person would in a real terminal
(tmux): four 1 s runs, the first ended by an injected brake fault and run again, a
Ctrl-C in the third and a resume; after every clean run the drive's error history has
no new entry (the campaign reads it, and `robbit epos2 faults` once the campaign is
off the bus); the fault named on the live line while it happens; at the end the table
and both figures, and the tracked speeds (the rig's Motive takes, aligned) within 1 %
of the rig plant's own.

A run that faults for the machine's load (a stale measurement, an overrun) is run
again, as the operator would.
"""

import glob
import json
import os
import re
import subprocess
import sys
import time

from tests.support.tmux import ROOT, term  # noqa: F401 (term: the fixture)


def _robbit(*args):
    return " ".join([sys.executable, "-m", "robbit"] + [str(a) for a in args])


def _drive_faults(cfg):
    r = subprocess.run([sys.executable, "-m", "robbit", "epos2", "--config", str(cfg), "faults"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    text = r.stdout + r.stderr
    assert "0x8130" not in text and "HEARTBEAT" not in text.upper(), text


def _prompt(run, finished):
    """The prompt of run ``run`` as the screen's last line: a new one, not an earlier one."""
    return r"run %d \(%d of 4 finished\)[^\n]*\n(?:[^\n]*\n)?[^\n]*q: stop the campaign > *\s*\Z" % (run, finished)


def _clean_run(term, run, finished):
    """Enter at run ``run``'s prompt until it ends clean (a load fault is run again)."""
    result = r"run %d (done|FAULTED)[^\n]*\n[^\n]*drive error history: [^\n]+" % run
    for _ in range(3):
        _, text = term.wait_for("ctl", _prompt(run, finished), 120)
        before = len(re.findall(result, text))
        term.keys("ctl", "Enter")
        deadline = time.monotonic() + 60
        while len(re.findall(result, text)) <= before:  # this run's result, not an earlier one's
            assert time.monotonic() < deadline, "no result of run %d:\n%s" % (run, text)
            time.sleep(0.3)
            text = term.screen("ctl")
        m = list(re.finditer(result, text))[-1]
        if m.group(1) == "done":
            assert "drive error history: no new entry" in m.group(0), text
            return text
    raise AssertionError("run %d never ran clean:\n%s" % (run, text))


def test_a_campaign_on_the_rig_with_a_fault_a_retry_a_ctrl_c_and_a_resume(term, tmp_path):
    cfg, out = tmp_path / "rig.toml", tmp_path / "campaign"
    term.start("rig", "cd %s && %s" % (ROOT, _robbit("rig", "--write-config", cfg, "--duration-s", "1", "--record",
                                                        tmp_path / "runs", "--fault", "brake_no_ack",
                                                        "--fault-at-s", "0.05")))
    term.wait_for("rig", r"rig ready", 120)
    campaign = _robbit("campaign", "run", "--config", cfg, "--motor-torque-Nm", "0.2,0.3", "--impulse-limit-Nms",
                       "0.05:0.06:2", "--duration-s", "1", "--out", out, "--seed", "4")
    term.start("ctl", "cd %s && %s; echo EXIT=$?" % (ROOT, campaign))
    term.wait_for("ctl", r"Type 'arm' to apply motor torque T = 0\.300 Nm:", 120)
    term.keys("ctl", "arm", "Enter")

    # 1. the injected fault: named on the live line while it happens, then recorded; run again
    term.wait_for("ctl", _prompt(1, 0), 120)
    term.keys("ctl", "Enter")
    _, text = term.wait_for("ctl", r"run 1 FAULTED[^\n]*", 60)
    live = re.search(r"FAULT brake link: ([a-z]+(?: [a-z]+)*)", text)
    assert live, text
    assert re.search(r"run 1 FAULTED \(the robot was made safe\): .*fault brake link: %s; folder runs/001_"
                     % live.group(1), text), text
    term.wait_for("ctl", r"it faulted last time \(brake link: %s\): fix the cause" % live.group(1), 30)
    _clean_run(term, 1, 0)
    _clean_run(term, 2, 1)

    # 2. Ctrl-C in the third run: the robot safe, the campaign stopped, its state saved
    term.wait_for("ctl", _prompt(3, 2), 120)
    term.keys("ctl", "Enter")
    term.wait_for("ctl", r"running 1\.0 s", 30)
    time.sleep(0.4)
    term.keys("ctl", "C-c")
    _, text = term.wait_for("ctl", r"EXIT=(\d+)", 60)
    assert "EXIT=130" in text, text
    assert "run 3 interrupted (SIGINT; the robot was made safe)" in text, text
    assert "campaign interrupted: 1 pending, 2 done, 1 interrupted" in text, text
    assert "next: robbit campaign resume %s" % out in text
    with open(out / "state.json") as f:
        state = json.load(f)
    assert state["stopped"] == "interrupted in run 3" and state["runs"]["3"]["status"] == "interrupted"
    _drive_faults(cfg)  # the campaign is off the bus now

    # 3. resume: pre-flight and arm again, the interrupted run first, nothing repeated
    term.clear("ctl")
    term.keys("ctl", "%s; echo EXIT=$?" % _robbit("campaign", "resume", out), "Enter")
    term.wait_for("ctl", r"Type 'arm'", 120)
    term.keys("ctl", "arm", "Enter")
    term.wait_for("ctl", r"it was interrupted last time", 120)
    _clean_run(term, 3, 2)
    _clean_run(term, 4, 3)
    _, text = term.wait_for("ctl", r"EXIT=(\d+)", 60)
    assert "EXIT=0" in text and "campaign finished: 4 done" in text, text
    assert "next: robbit campaign report %s" % out in text
    _drive_faults(cfg)

    # 4. the report: the table on screen, both figures, the tracked speeds against the plant's
    term.clear("ctl")
    term.keys("ctl", "%s; echo EXIT=$?" % _robbit("campaign", "report", out), "Enter")
    _, text = term.wait_for("ctl", r"EXIT=(\d+)", 180)
    assert "EXIT=0" in text, text
    assert re.search(r"run try +T \[Nm\] dz \[Nms\] status", text), text
    assert re.search(r"\n +1 +1 +0\.\d+ +0\.0\d+ faulted .* brake link: %s" % live.group(1), text), text
    assert (out / "fig12.png").stat().st_size > 10000 and (out / "fig11.png").stat().st_size > 10000
    with open(out / "campaign.json") as f:
        rows = json.load(f)
    done = [r for r in rows if r["status"] == "done"]
    assert sorted(r["run"] for r in done) == [1, 2, 3, 4], rows
    for r in done:
        assert r["speed_source"] == "tracking", r
        own = _plant_speed(out / r["folder"], str(tmp_path / "motive" / r["take"]))
        assert abs(r["mean_speed_m_per_s"] - own) <= 0.01 * abs(own), (r, own)
    term.keys("rig", "C-c")
    term.wait_for("rig", r"rig stopped \(Ctrl-C\)", 20)


def _plant_speed(run_dir, take_path):
    """The rig plant's own converged speed over the run's window: the brake commands
    of the tracked second half (as hil.run_report.experiment_point takes them) matched
    by number to the board's engage commands in the rig's truth (no alignment), x from
    the plant; with fewer than two, the second half mapped by the alignment."""
    from analysis.tracking.motive import read_motive_csv
    from hil.run_report import RunFolder, hop_estimates, read_pose_csv
    from hil.summary import interpolate

    run = RunFolder(str(run_dir))
    commands = [t for t, _ in hop_estimates(run.ticks)]
    t = read_pose_csv(os.path.join(str(run_dir), "tracking.csv"))["t_s"]
    half = t[0] + 0.5 * (t[-1] - t[0])
    late = [i for i, c in enumerate(commands) if half <= c <= t[-1]]
    with open(take_path[:-4] + ".truth.json") as f:
        engage = json.load(f)["engage_commanded_s"]
    assert len(engage) == len(commands), (engage, commands)
    take = read_motive_csv(take_path)
    if len(late) >= 2:
        a, b = engage[late[0]], engage[late[-1]]
    else:  # fewer than two cycles in the second half: over it, in the take's clock by the alignment
        with open(os.path.join(str(run_dir), "motive", "alignment.json")) as f:
            al = json.load(f)
        a, b = [(tc - al["offset_s"]) / (1 + al["drift_ppm"] * 1e-6) for tc in (half, t[-1])]
    return (interpolate(take.t_s, take.x_m, b) - interpolate(take.t_s, take.x_m, a)) / (b - a)
