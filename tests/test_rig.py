"""`robbit rig` as a process, with `robbit run --yes` against it: faults injected into
the rig reach the controller, which ends safe and says so in its exit status."""

import json
import os

import pytest

from tests.support.runs import run_against_rig, start_rig, stop_rig


def test_rig_prints_the_lab_configuration_it_writes(tmp_path):
    proc, cfg = start_rig(tmp_path)
    out, err = stop_rig(proc, tmp_path)
    assert proc.returncode == 0
    import tomllib

    from host.lab_config import LabConfig

    printed = tomllib.loads(out)
    assert printed == tomllib.loads(cfg.read_text())
    lab = LabConfig(printed)  # what robbit run loads
    assert lab.can["interface"] == "slcan" and lab.can["channel"].startswith("/dev/pts/")
    assert lab.drive["master_heartbeat_ms"] > 0  # heartbeat supervision on
    assert "rig stopped (Ctrl-C)" in err


@pytest.mark.parametrize("fault, names", [
    ("drive_emcy", ("drive fault",)),
    ("drive_runaway", ("motor current beyond command",)),
])
def test_a_fault_injected_into_the_rig_ends_the_run_safe_with_exit_6(tmp_path, fault, names):
    proc, cfg = start_rig(tmp_path, "--fault", fault, "--fault-at-s", "0.4", "--duration-s", "2")
    # what is tested is the injected fault: a loaded shared machine must not fault the
    # controller first on its timing checks (as in test_lab_run)
    r, out, err = run_against_rig(proc, cfg, tmp_path, control={"stale_after_us": 200000}, run={"overrun_ms": 500.0})
    assert r.returncode == 6, r.stdout + r.stderr
    assert "inject: %s" % fault in err
    folder = r.stdout.split("recording: ")[1].split()[0]
    with open(os.path.join(folder, "summary.json")) as f:
        summary = json.load(f)
    assert summary["faults"][0]["fault"] in names
    # safe at the end: the last RPDO1 the controller sent is zero current, drive disabled
    import can

    last = [m for m in can.LogReader(os.path.join(folder, "can.log")) if m.arbitration_id == 0x201][-1]
    assert bytes(last.data) == b"\x00\x00\x00\x00"


@pytest.mark.parametrize("name", sorted(__import__("hil.faults", fromlist=["FAULTS"]).FAULTS))
def test_every_fault_can_be_injected_into_the_rig_and_cleared(name):
    """Each fault's hooks run against the rig's devices (no controller attached: the
    drive's own frames pass the CAN fault filters)."""
    from hil.faults import FAULTS
    from hil.rig import EmulatedRobot
    from hil.scenario import Scenario

    rig = EmulatedRobot(Scenario(), faults=[name], fault_at_s=0.0)
    try:
        rig.torque_at_s = 0.0  # as if the controller had started
        kinds = []
        t = 0.0
        while t < 1.2:
            kinds += [k for k, _ in rig.step(t)]
            t += 1e-3
        f = FAULTS[name]
        if f.expect != "startup":
            assert "inject" in kinds
            assert ("clear" in kinds) == f.transient
    finally:
        rig.close()
