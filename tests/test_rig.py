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
    assert lab.can["interface"] == "slcan"
    assert lab.drive["master_heartbeat_ms"] > 0  # heartbeat supervision on
    assert "rig stopped (Ctrl-C)" in err
    # the ports by names that existed only while the rig ran (links to its ptys)
    for path in (lab.can["channel"], lab.brake["port"]):
        assert "/robbit" in path and "/rig-" in path and not path.startswith("/dev/")
        assert not os.path.lexists(path)


def test_a_stale_rig_configuration_fails_with_one_line(tmp_path):
    import subprocess
    import sys

    from tests.support.runs import ROOT

    proc, cfg = start_rig(tmp_path)
    import tomllib

    channel = tomllib.loads(cfg.read_text())["can"]["channel"]
    assert os.path.realpath(channel).startswith("/dev/pts/")  # while the rig runs
    stop_rig(proc, tmp_path)
    r = subprocess.run([sys.executable, "-m", "robbit", "run", "--config", str(cfg), "--yes"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 3
    assert r.stderr.strip().splitlines() == [
        "robbit run: no CAN adapter answers on %s (no such device): is the rig running? robbit rig" % channel]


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


def test_the_wall_clock_devices_record_plant_rows_at_the_plant_rate():
    """WallDevices (the rig's and the real-time HIL's device side) with a recorder
    attached: one plant row per plant period, each a row of plant.csv's columns."""
    from hil.scenario import Scenario
    from hil.wall_devices import WallDevices
    from host.recording import PLANT_COLUMNS

    class Table(list):
        pass

    class Rec:
        plant, hops = Table(), Table()

    sc = Scenario()
    devices = WallDevices(sc)
    try:
        devices.record_to(Rec)
        t = 0.0
        for _ in range(200):
            t += 1e-3
            assert devices.step(t) == []  # no controller, no faults: nothing to report
    finally:
        devices.close()
    assert abs(len(Rec.plant) - 0.2 * sc.plant_rate_hz) <= 1  # the first row at the first step
    assert all(len(row) == len(PLANT_COLUMNS) for row in Rec.plant)
    assert [t for t, _ in devices.samples] == [row[0] for row in Rec.plant]
    assert Rec.hops == [] and devices.hops == 0


def test_the_lab_toml_writer_round_trips(tmp_path):
    import tomllib

    from hil.wall_devices import toml_text, write_lab_toml

    sections = {"can": {"interface": "slcan", "bitrate": 1000000}, "run": {"overrun_ms": 20.0, "yes": True}}
    assert tomllib.loads(toml_text(sections)) == sections
    write_lab_toml(str(tmp_path / "lab.toml"), sections)
    assert (tmp_path / "lab.toml").read_text() == toml_text(sections)
