"""The brake board's AVR image in real time: ``robbit hil --clock realtime --brake-board
avr`` (the rig with it: tests/test_brake_avr_rig.py). simavr runs the image paced to the wall
clock behind the brake pty (sim_plant/avr_board/paced.py), the controller (``robbit
run`` in its own process) opens that pty as the Uno's USB serial port, and the servo
pulses the firmware writes to Timer1 move the block the plant sees.

Skips like tests/test_brake_avr.py without the toolchain or the runner (fails under
CI); the bad-input tests that need no image run everywhere. Real-time runs on this
shared 2-core machine: a run that ends in a host-timing fault is tried once more, as in
tests/test_hil_realtime.py.
"""

import json
import os
import re
import time

import pytest

from hil.scenario import Scenario
from sim_plant.avr_board import AvrBoardError
from tests.support.need import need_avr
from tests.support.runs import ATTEMPTS, host_timing, retried_run, run_cli

DURATION_S = 2.0
# host timing is the HIL's (its TIMING_FAULTS, host_timing), none of it the brake board's.
# "motor current beyond command" was taken for it too while the slcan port left a
# backlog undrained (TPDOs 11 ms old judged against a newer command, issue 16); no more


def _slow_simavr(monkeypatch):
    """simavr at 2/3 of real time: 1.5 us of wall per simulated us."""
    from sim_plant.avr_board import board as avr_board

    real = avr_board._Runner.run

    def slow(self, cycle):
        span_s = (cycle - self.cycle) / 16e6
        t = time.monotonic()
        r = real(self, cycle)
        time.sleep(max(0.0, 1.5 * span_s - (time.monotonic() - t)))
        return r

    monkeypatch.setattr(avr_board._Runner, "run", slow)


def _no_python_board(monkeypatch):
    """The Python twin must not run at all: constructing it fails the run."""
    import sim_plant.brake_emulator as be

    def refuse(self, *a, **kw):
        raise AssertionError("the python brake board was built in an --brake-board avr run")

    # in the modules that build it, not on the class: a compiled copy makes it an
    # extension type, whose methods cannot be replaced (sim_plant/accel.py)
    import hil.robot

    refusing = type("RefusedBrakeEmulator", (be.BrakeEmulator,), {"__init__": refuse})
    monkeypatch.setattr(be, "BrakeEmulator", refusing)
    monkeypatch.setattr(hil.robot, "BrakeEmulator", refusing)


@pytest.fixture(scope="module")
def avr_rt_run(tmp_path_factory):
    need_avr()
    from hil.realtime import run_realtime_hil

    root = str(tmp_path_factory.mktemp("hil_avr_rt"))
    with pytest.MonkeyPatch.context() as mp:
        _no_python_board(mp)
        return retried_run(lambda attempt: run_realtime_hil(
            Scenario(duration_s=DURATION_S, clock="realtime", brake_board="avr"), out_root=root, plots=False,
            progress=False))


def test_realtime_run_with_the_avr_board_hops_and_says_what_ran(avr_rt_run):
    folder, summary, timing = avr_rt_run
    assert os.path.basename(folder).endswith("_s0_avr_rt")
    assert summary["brake_board"] == "avr" and timing["brake_board"] == "avr" and summary["clock"] == "realtime"
    # no brake fault; a host-timing fault in both tries is this loaded machine's (reported)
    assert not summary["faults"] or host_timing(summary["faults"]), summary["faults"]
    assert summary["hops"] >= 2, summary["faults"]
    # the block the plant saw came from the image's pulses: command to engagement takes the
    # servo travel (12 deg at 3.2 ms/deg) plus up to one 20 ms pulse period, and at most
    # about a third of a flywheel turn for the next pin
    b = timing["brake_command_to_engagement_ms"]
    assert b["n"] >= 2 and 38 < b["median"] < 200, b
    # Timer1's pulse on pin 9, measured in cycles: 1500 us released (90 deg), 2000 us
    # engaged (150 deg); a new width at boot, the pre-flight's test and each command
    servo = timing["avr_servo"]
    assert servo["pulse_widths_us"] == [1500.0, 2000.0]
    assert servo["new_widths"] >= 1 + 2 + 2 * summary["hops"] - 1
    with open(os.path.join(folder, "lab.toml"), encoding="utf-8") as f:
        assert '[brake]\nport = "/dev/pts/' in f.read()  # the controller opened a serial port


def test_realtime_avr_board_kept_up_with_the_wall_clock(avr_rt_run):
    _, _, timing = avr_rt_run
    p = timing["avr_pacing"]
    assert p["kept_up"] is True and p["busy_max"] <= p["max_busy"] == 1.0
    # paced to the wall clock: the AVR's time and the wall time it ran agree
    assert p["wall_s"] > DURATION_S and p["avr_over_wall"] == pytest.approx(1.0, abs=0.01)
    assert p["simulated_MHz"] > p["needed_MHz"] == 16.0
    assert p["realtime_headroom"] == pytest.approx(p["simulated_MHz"] / 16.0, abs=0.01)
    assert 0 < p["behind_ms"]["p50"] <= p["behind_ms"]["p99"] <= p["behind_ms"]["max"]


def test_realtime_cli_prints_how_simavr_kept_up(tmp_path, capsys):
    need_avr()
    for _ in range(ATTEMPTS):
        rc, out, err = run_cli(["hil", "--clock", "realtime", "--brake-board", "avr", "--duration-s", "1",
                                "--out", str(tmp_path), "--no-plots"], capsys)
        if rc == 0:
            break
    assert rc == 0, out + err
    rows = {line[:24].strip(): line[25:] for line in out.splitlines()}  # print_summary's "%-24s %s"
    assert rows["run folder"].endswith("_avr_rt")
    assert "16 needed" in rows["brake board (simavr)"] and "kept up: yes" in rows["brake board (simavr)"]


def test_a_runner_that_dies_mid_run_is_a_clear_error_and_the_run_ends_safe(tmp_path, monkeypatch):
    need_avr()
    import can

    from hil.realtime import run_realtime_hil
    from sim_plant.avr_board.paced import PacedAvrBoard

    real = PacedAvrBoard.advance

    def advance(self, now_us):  # the simulator dies at the first hop's release
        if self._proc is not None and len(self.model.pulses) >= 5:
            self._proc.proc.kill()
        return real(self, now_us)

    monkeypatch.setattr(PacedAvrBoard, "advance", advance)
    for attempt in range(ATTEMPTS):  # a host-timing fault before the first hop: once more
        folder = str(tmp_path / ("run%d" % attempt))
        try:
            _, summary = run_realtime_hil(Scenario(duration_s=DURATION_S, clock="realtime", brake_board="avr"),
                                          folder=folder, plots=False, progress=False)
        except AvrBoardError as e:
            assert re.search(r"the simulated brake board failed .*saw its brake port vanish", str(e)), e
            break
        assert host_timing(summary["faults"]), summary
    else:
        pytest.fail("the runner was never killed: each run ended in a host-timing fault first")
    events = [json.loads(ln) for ln in open(os.path.join(folder, "events.jsonl"), encoding="utf-8")]
    assert events[-1]["kind"] == "aborted" and "AvrBoardError" in events[-1]["error"]
    with open(os.path.join(folder, "timing.json"), encoding="utf-8") as f:
        timing = json.load(f)
    assert timing["brake_board"] == "avr" and "AvrBoardError" in timing["error"]
    assert timing["controller_exit"] == 6  # the run ended in a fault
    # the controller saw the port go, ended in FAULT and left the drive safe
    ctl = os.path.join(folder, "controller")
    with open(os.path.join(ctl, "summary.json"), encoding="utf-8") as f:
        faults = json.load(f)["faults"]
    assert faults and faults[0]["fault"] == "brake link", faults
    last = [m for m in can.LogReader(os.path.join(ctl, "can.log")) if m.arbitration_id == 0x201][-1]
    assert bytes(last.data) == b"\x00\x00\x00\x00"


def test_a_simavr_that_cannot_keep_up_fails_the_realtime_run_clearly(tmp_path, monkeypatch, capsys):
    need_avr()
    _slow_simavr(monkeypatch)
    rc, out, err = run_cli(["hil", "--clock", "realtime", "--brake-board", "avr", "--duration-s", "1",
                            "--out", str(tmp_path), "--no-plots"], capsys)
    assert rc == 1 and out == "" and "Traceback" not in err
    assert err.startswith("robbit hil: simavr cannot keep up with the wall clock: ") and "16 MHz" in err
    (folder,) = os.listdir(tmp_path)
    with open(tmp_path / folder / "timing.json", encoding="utf-8") as f:
        timing = json.load(f)
    assert timing["avr_pacing"]["kept_up"] is False and timing["avr_pacing"]["busy_max"] > 1.0
    events = (tmp_path / folder / "events.jsonl").read_text()
    assert '"aborted"' in events and "cannot keep up" in events
    # the controller ended on the vanished port: pre-flight refused (4) or the run faulted (6)
    assert timing["controller_exit"] in (4, 6)


def test_without_the_runner_the_realtime_run_is_refused_with_the_fix(tmp_path, monkeypatch, capsys):
    from sim_plant.avr_board import board as avr_board

    monkeypatch.setattr(avr_board, "RUNNER", tmp_path / "no_runner")
    rc, out, err = run_cli(["hil", "--clock", "realtime", "--brake-board", "avr", "--duration-s", "1",
                            "--out", str(tmp_path / "runs"), "--no-plots"], capsys)
    assert rc == 1 and out == ""
    # without the toolchain it is the toolchain that is named first; either way the fix
    assert err.startswith("robbit hil: --brake-board avr: ") and ("scripts/setup builds it" in err
                                                                   or "apt-get install" in err)
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    (folder,) = os.listdir(tmp_path / "runs")  # the folder names the board and keeps the reason
    assert folder.endswith("_avr_rt")
    events = (tmp_path / "runs" / folder / "events.jsonl").read_text()
    assert '"aborted"' in events and "--brake-board avr" in events


def test_realtime_faults_point_to_the_rig_with_the_avr_board(capsys):
    rc, _, err = run_cli(["hil", "--clock", "realtime", "--brake-board", "avr", "--fault", "brake_no_ack"], capsys)
    assert rc == 2 and "robbit rig --brake-board avr --fault brake_no_ack" in err


# -- simavr against the wall clock, without the harness ---------------------------------

def _pace(board, seconds):
    """Advance ``board`` to the wall clock every 0.5 ms for ``seconds``."""
    t0 = time.monotonic_ns()
    while time.monotonic_ns() - t0 < seconds * 1e9:
        board.advance((time.monotonic_ns() - t0) // 1000)
        time.sleep(0.0005)


def test_paced_board_measures_simulated_against_wall_time(image):
    from sim_plant.avr_board.paced import PacedAvrBoard

    board = PacedAvrBoard(image=image.elf, boot_delay_us=0)
    try:
        _pace(board, 1.0)
        p = board.pacing()
    finally:
        board.close()
    assert p["kept_up"] and 0 < p["busy_max"] < 1.0
    assert p["wall_s"] == pytest.approx(1.0, abs=0.05) and p["avr_over_wall"] == pytest.approx(1.0, abs=0.01)
    assert p["simulated_s"] == pytest.approx(p["avr_s"], abs=0.01)
    assert p["simulated_MHz"] > 16.0


def test_a_simavr_slower_than_the_wall_clock_is_named_and_fails(image, monkeypatch):
    from sim_plant.avr_board.paced import PacedAvrBoard

    _slow_simavr(monkeypatch)
    board = PacedAvrBoard(image=image.elf, boot_delay_us=0)
    try:
        with pytest.raises(AvrBoardError, match=r"simavr cannot keep up with the wall clock: .* real time needs 16 MHz"):
            _pace(board, 5.0)
        assert board.pacing()["kept_up"] is False and board.pacing()["busy_max"] > 1.0
    finally:
        board.close()


def test_paced_board_refuses_bad_settings(image):
    from sim_plant.avr_board.paced import PacedAvrBoard

    for kw in ({"window_us": 0}, {"window_us": 0.5}, {"max_busy": 0.0}):
        with pytest.raises(ValueError):
            PacedAvrBoard(image=image.elf, boot_delay_us=0, **kw)


def test_garbage_lands_between_the_boards_frames_not_inside_one(image):
    """The AVR's bytes leave one byte time apart, so garbage injected while a frame is on
    the line would cut it (a corrupted frame, another fault than serial_garbage): it
    waits for the frame's last byte, as the Python twin's lands between whole frames."""
    from firmware.brake import protocol as P
    from tests.support.brake import Bench, frames_of

    b = Bench(image.elf)
    try:
        b.run_us(20000)
        b.rx.clear()
        b.send(P.encode(P.T_PING, 7))
        for _ in range(400):  # until the HEARTBEAT's first byte is through
            b.run_us(10, step=10)
            if b.rx:
                break
        assert b.rx[:1] == bytes([P.START]) and len(b.rx) < P.OVERHEAD + 1
        junk = bytes([P.START, 0x55, 0x01])
        b.board.inject_garbage(junk)
        b.run_us(5000)
        frames = frames_of(bytes(b.rx))
        assert [(t, s) for t, s, _ in frames] == [(P.T_HEARTBEAT, 7)]
        assert bytes(b.rx).endswith(junk)  # delivered, after the frame
    finally:
        b.close()
