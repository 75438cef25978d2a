"""`robbit run` on emulated devices: configuration errors, pre-flight failures and the
arm step. The drive is the EPOS2 emulator behind python-can's virtual bus (pumped by
its real-time thread), the brake the Arduino emulator on a pseudo-terminal."""

import os

import pytest

from robbit.cli import main
from host.lab_config import LabConfig, load_lab_config
from firmware.config import ConfigError
from tests.support.drive import DriveOptions
from tests.support.runs import lab_config


@pytest.fixture
def drive_options():
    # the emulated drive as real-time as the controller run in this process (FIFO 40)
    return DriveOptions(rt_priority=40)


@pytest.mark.parametrize("bad, words", [
    ({"can": {"bitrate": 123456}}, ["can.bitrate", "bit/s"]),
    ({"brake": {"baudrate": "fast"}}, ["brake.baudrate", "baud"]),
    ({"control": {"motor_torque_Nm": 2.0}}, ["control.motor_torque_Nm", "Nm", "[0.0, 1.0]"]),
    ({"run": {"duration": 3}}, ["unknown field run.duration"]),
    ({"motor": {}}, ["unknown section [motor]"]),
])
def test_bad_configuration_names_field_unit_and_range(bad, words):
    with pytest.raises(ConfigError) as e:
        LabConfig(bad)
    for w in words:
        assert w in str(e.value)


def test_cli_refuses_a_bad_file_before_touching_any_device(tmp_path, capsys):
    path = tmp_path / "lab.toml"
    path.write_text("[can]\nbitrate = 5\n")
    assert main(["run", "--config", str(path), "--yes"]) == 2
    assert "can.bitrate = 5 bit/s is out of range" in capsys.readouterr().err
    path.write_text("[can\n")
    assert main(["run", "--config", str(path), "--yes"]) == 2
    assert "not valid TOML" in capsys.readouterr().err
    with pytest.raises(ConfigError):
        load_lab_config(str(tmp_path / "missing.toml"))


def test_preflight_reports_a_silent_brake_and_never_applies_torque(tmp_path, capsys, drive, run_folder):
    channel, emu = drive.channel, drive.emu
    master, slave = os.openpty()  # a serial port with nothing behind it
    try:
        cfg = lab_config(tmp_path, channel, os.ttyname(slave))
        assert main(["run", "--config", cfg, "--yes", "--folder", str(run_folder)]) == 4
    finally:
        os.close(master)
        os.close(slave)
    err = capsys.readouterr().err
    assert "[FAILED] brake READY" in err
    assert emu.setpoint_mA == 0 and emu.state != 4  # OPERATION_ENABLED: never left enabled
    assert os.path.exists(run_folder.path / "events.jsonl")


def test_not_armed_drives_nothing(tmp_path, capsys, monkeypatch, drive, brake, run_folder):
    channel, emu = drive.channel, drive.emu
    cfg = lab_config(tmp_path, channel, brake.path)
    monkeypatch.setattr("builtins.input", lambda prompt: "no")
    assert main(["run", "--config", cfg, "--folder", str(run_folder)]) == 5
    err = capsys.readouterr().err
    assert "[ok] drive commissioning" in err and "[ok] brake test engage" in err
    # the servo model: 40 deg of travel at 3167 us/deg from the pulse that starts it
    assert "[ok] servo travel ACK to IN_PLACE 126.7 ms (board clock)" in err
    assert "[ok] brake READY\n" in err and "(none)" not in err  # nothing to add: no detail
    assert "not armed" in err
    assert emu.setpoint_mA == 0


def test_armed_run_hops_the_flywheel_and_ends_safe(tmp_path, capsys, drive, brake, run_folder):
    channel, emu = drive.channel, drive.emu
    # the drive's own free flywheel: no brake block ever stops it (brake-stop check off)
    cfg = lab_config(tmp_path, channel, brake.path, run={"duration_s": 1.0, "overrun_ms": 50.0},
                     control={"stall_check_ms": 0.0, "stale_after_us": 50000, "brake_stop_ms": 0.0})
    assert main(["run", "--config", cfg, "--yes", "--folder", str(run_folder)]) == 0
    out = capsys.readouterr().out
    assert "recording:" in out
    assert emu.state != 4 and abs(emu.current_mA) < 1.0  # disabled, no current at the end
    rows = run_folder.lines("ticks.csv")
    assert len(rows) > 500
    # a free flywheel (no body) charges: the torque was applied, then removed
    assert any(r.split(",")[4] != "0" for r in rows[1:])


def test_status_line_shows_state_flywheel_impulse_and_model_speed(capsys):
    import io

    from firmware.config import ControllerConfig
    from firmware.controller import TickRecord
    from robbit.commands.run import StatusLine, model_speed_estimate

    cfg = ControllerConfig()
    est = model_speed_estimate(cfg, duration_s=4.0)
    assert est is not None and 0.0 < abs(est) < 2.0
    out = io.StringIO()
    line = StatusLine(cfg, 10.0, stream=out, speed_estimate_m_per_s=est)
    rec = TickRecord()
    rec.state, rec.velocity_rpm, rec.brake, rec.impulse_uNms = 2, 1353, 1, 59140
    line(0.2, rec)
    rec.brake = 0
    line(0.35, rec)
    rec.brake = 1
    line(0.5, rec)
    text = out.getvalue().split("\r")[-1]
    assert "BRAKE" in text and "impulse/hop 0.0591 Nms" in text and "hops   2" in text
    assert "flywheel   59.0 rad/s" in text  # 1353 rpm at the motor / 2.4
    assert "3.33 Hz" in text and "(model)" in text


def test_status_line_names_a_fault_and_drops_the_stale_rate_and_speed():
    import io

    from firmware.config import ControllerConfig
    from firmware.controller import TickRecord
    from firmware.states import FAULT
    from robbit.commands.run import StatusLine

    out = io.StringIO()
    line = StatusLine(ControllerConfig(), 10.0, stream=out, speed_estimate_m_per_s=0.52)
    rec = TickRecord()
    for t in (0.1, 0.4, 0.7):
        rec.state, rec.brake = 2, 1
        line(t, rec)
        rec.brake = 0
        line(t + 0.05, rec)
    assert "Hz" in out.getvalue().split("\r")[-1] and "(model)" in out.getvalue()
    line.fault({"t_s": 0.76, "fault": "brake link", "detail": "0x2", "drive": "ok", "brake": "missed brake deadline"})
    rec.state = FAULT
    line(0.76, rec)  # at once, not at the next display period
    text = out.getvalue().split("\r")[-1]
    assert "FAULT brake link: missed brake deadline" in text
    assert "Hz" not in text and "speed" not in text
    # one hop, long ago: no rate either
    line2 = StatusLine(ControllerConfig(), 10.0, stream=io.StringIO(), speed_estimate_m_per_s=0.52)
    rec.state, rec.brake = 2, 1
    line2(0.1, rec)
    assert "Hz" not in line2.text(5.0, rec) and "speed" not in line2.text(5.0, rec)


def test_a_fault_ends_the_run_at_once_and_is_named_with_its_cause(tmp_path, capsys, drive, brake, run_folder):
    import threading
    import time

    emu = drive.emu
    cfg = lab_config(tmp_path, drive.channel, brake.path, run={"duration_s": 20.0, "overrun_ms": 50.0,
                                                                 "display_hz": 20.0},
                     control={"stall_check_ms": 0.0, "stale_after_us": 50000, "brake_stop_ms": 0.0})

    def stop_acknowledging_once_running():
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            path = run_folder.path / "events.jsonl"
            if path.exists() and '"start"' in path.read_text():
                break
            time.sleep(0.05)
        brake.emu.stop_acknowledging()  # the next brake command goes unanswered

    threading.Thread(target=stop_acknowledging_once_running, daemon=True).start()
    t0 = time.monotonic()
    assert main(["run", "--config", cfg, "--yes", "--folder", str(run_folder)]) == 6
    assert time.monotonic() - t0 < 15.0  # not the 20 s duration
    out, err = capsys.readouterr()
    fault = run_folder.events()
    row = [e for e in fault if e["kind"] == "fault"][0]
    words = "brake link: %s" % row["brake"]
    assert row["brake"] != "none"
    assert "FAULT " + words in err  # on the live line
    assert "faults: " + words in out and "the run ended in a fault at" in err
    stop = [e for e in fault if e["kind"] == "stop"][0]
    assert stop["reason"] == "fault: " + words and stop["t_s"] - row["t_s"] < 0.1
    assert emu.state != 4 and abs(emu.current_mA) < 1.0
    assert main(["report", str(run_folder), "--no-plots"]) == 0
    report = capsys.readouterr().out
    assert "ended        faulted (%s)" % words in report and "brake link at " in report


def test_preflight_gives_the_measured_servo_travel_to_the_speed_hold(tmp_path, capsys, monkeypatch, drive, brake,
                                                                     run_folder):
    channel, emu = drive.channel, drive.emu
    cfg = lab_config(tmp_path, channel, brake.path, control={"speed_hold": 1})
    monkeypatch.setattr("builtins.input", lambda prompt: "no")
    assert main(["run", "--config", cfg, "--folder", str(run_folder)]) == 5
    err = capsys.readouterr().err
    assert "[ok] servo travel ACK to IN_PLACE 126.7 ms (board clock) (given to the speed hold)" in err
    assert emu.setpoint_mA == 0


def test_armed_run_with_the_hold_probes_for_the_pins_first(tmp_path, capsys, drive, brake, run_folder):
    channel, emu = drive.channel, drive.emu
    # a free flywheel has no pins: the probe gives up after its 200 ms, then the hops
    cfg = lab_config(tmp_path, channel, brake.path, run={"duration_s": 1.5, "overrun_ms": 50.0},
                     control={"stall_check_ms": 0.0, "stale_after_us": 50000, "speed_hold": 1,
                              "pin_probe_ms": 200.0, "brake_stop_ms": 0.0})
    assert main(["run", "--config", cfg, "--yes", "--folder", str(run_folder)]) == 0
    assert emu.state != 4 and abs(emu.current_mA) < 1.0
    events = run_folder.events()
    kinds = [e["kind"] for e in events]
    assert "pin_probe" in kinds and kinds.index("pin_probe") < kinds.index("start")
    start = events[kinds.index("start")]
    assert start["pins_known"] is False and start["t_s"] >= 0.2
    assert abs(start["servo_travel_ms"] - 126.68) < 0.01  # from the pre-flight engage test
    rows = run_folder.lines("ticks.csv")
    head = rows[0].split(",")
    i_state, i_cur = head.index("state"), head.index("current_mA")
    states = [int(r.split(",")[i_state]) for r in rows[1:]]
    currents = [int(r.split(",")[i_cur]) for r in rows[1:]]
    probe = [c for s, c in zip(states, currents) if s == 2][:150]
    assert probe and max(abs(c) for c in probe) <= 300  # the probe's current limit
    assert 1 in states[states.index(2):]  # CHARGE after the probe


# -- an orderly end leaves the drive clean (issue 23) -------------------------------------------

def _assert_drive_clean_after(emu, history_before):
    """The drive's watch of the PC is off, and stays quiet after our heartbeat stopped
    (well past the consumer's 50 ms): switch-on disabled, no new error history entry."""
    import time

    from firmware.epos2 import cia402
    from sim_plant.epos2_emulator.dictionary import EMCY_HEARTBEAT

    assert emu.dictionary.value(0x1016, 1) == 0
    time.sleep(0.3)
    assert EMCY_HEARTBEAT not in emu.emcy_sent
    assert emu.state == cia402.SWITCH_ON_DISABLED
    assert emu.error_history == history_before


def test_not_armed_leaves_the_drive_clean(tmp_path, capsys, monkeypatch, drive, brake, run_folder):
    emu = drive.emu
    before = list(emu.error_history)
    armed_at_prompt = []
    cfg = lab_config(tmp_path, drive.channel, brake.path)

    def answer(prompt):
        armed_at_prompt.append(emu.dictionary.value(0x1016, 1))  # the drive watches the PC while the operator decides
        return "no"

    monkeypatch.setattr("builtins.input", answer)
    assert main(["run", "--config", cfg, "--folder", str(run_folder)]) == 5
    assert armed_at_prompt == [(0x7F << 16) | 50]
    _assert_drive_clean_after(emu, before)
    assert any(e["kind"] == "supervision_off" and e["disarmed"] for e in run_folder.events())


def test_a_run_that_ends_leaves_the_drive_clean(tmp_path, capsys, drive, brake, run_folder):
    emu = drive.emu
    before = list(emu.error_history)
    cfg = lab_config(tmp_path, drive.channel, brake.path, run={"duration_s": 0.5, "overrun_ms": 50.0},
                     control={"stall_check_ms": 0.0, "stale_after_us": 50000, "brake_stop_ms": 0.0})
    assert main(["run", "--config", cfg, "--yes", "--folder", str(run_folder)]) in (0, 6)
    _assert_drive_clean_after(emu, before)


def test_ctrl_c_mid_run_leaves_the_drive_clean(tmp_path, capsys, drive, brake, run_folder):
    import signal
    import threading

    emu = drive.emu
    before = list(emu.error_history)
    cfg = lab_config(tmp_path, drive.channel, brake.path, run={"duration_s": 10.0, "overrun_ms": 50.0},
                     control={"stall_check_ms": 0.0, "stale_after_us": 50000, "brake_stop_ms": 0.0})
    pid = os.getpid()

    def interrupt_once_running():
        import time

        deadline = time.monotonic() + 30
        while not (run_folder.path / "events.jsonl").exists() or '"start"' not in \
                (run_folder.path / "events.jsonl").read_text():
            if time.monotonic() > deadline:
                return
            time.sleep(0.05)
        time.sleep(0.3)
        os.kill(pid, signal.SIGINT)

    t = threading.Thread(target=interrupt_once_running, daemon=True)
    t.start()
    assert main(["run", "--config", cfg, "--yes", "--folder", str(run_folder)]) == 130
    t.join()
    _assert_drive_clean_after(emu, before)
