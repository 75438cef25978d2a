"""The brake board's AVR image in the HIL (``--brake-board avr``): deterministic runs,
tracking the Python board, the brake faults of the fault matrix, and failures of the
simulation as clear errors with the recording closed. Skips like tests/test_brake_avr.py
without the toolchain, fails under CI."""

import json
import os

import pytest

from sim_plant.avr_board import AvrBoard, AvrBoardError
from tests.support.need import need_avr


def _hops(folder):
    import csv

    with open(os.path.join(folder, "hops.csv"), newline="") as f:
        return [(float(r["t_s"]), float(r["impulse_Nms"])) for r in csv.DictReader(f)]


@pytest.fixture(scope="module")
def hil_runs(tmp_path_factory):
    need_avr()
    from hil.lockstep import run_lockstep
    from hil.scenario import Scenario

    out = tmp_path_factory.mktemp("hil_avr")
    runs = {}
    for name, board in (("python", "python"), ("avr", "avr"), ("avr_again", "avr")):
        folder, summary = run_lockstep(Scenario(brake_board=board), folder=str(out / name), progress=False,
                                       plots=False)
        runs[name] = (folder, summary)
    return runs


def test_hil_default_run_with_the_avr_board_is_deterministic(hil_runs):
    (a, sa), (b, sb) = hil_runs["avr"], hil_runs["avr_again"]
    assert sa["brake_board"] == "avr" and hil_runs["python"][1]["brake_board"] == "python"
    for name in ("ticks.csv", "plant.csv", "hops.csv", "can.log", "brake_link.log", "summary.json", "events.jsonl"):
        with open(os.path.join(a, name), "rb") as fa, open(os.path.join(b, name), "rb") as fb:
            assert fa.read() == fb.read(), name


def test_hil_with_the_avr_board_tracks_the_python_board(hil_runs):
    """Every hop of the default run, within a tick (1 ms) and 0.5 % of impulse, and the
    controller's decisions tick by tick: the twin models what the image does in time
    (each byte's line time both ways, replies when due plus the sketch's reply latency,
    the setup time that sets the 20 ms pulse phase). Without that the gaits parted at the
    third hop (0.860 s against 0.982 s): a command or READY that the twin took at once
    and the image a line time later caught another pulse, or started the run 2 ms later
    against the pulse phase."""
    (p, sp), (a, sa) = hil_runs["python"], hil_runs["avr"]
    hp, ha = _hops(p), _hops(a)
    assert len(hp) == len(ha) >= 15
    for (tp, ip), (ta, ia) in zip(hp, ha):
        assert abs(tp - ta) <= 0.001, (tp, ta)
        assert abs(ip - ia) <= 0.005 * ip, (ip, ia)
    assert abs(sp["impulse_error_median_Nms"] - sa["impulse_error_median_Nms"]) <= 0.0005
    assert sa["faults"] == [] and sp["faults"] == []
    # today the two runs are the same tick for tick (the servo model's 0.06 degree and
    # the runner's pulse phase stay below the 1 ms tick)
    for name in ("ticks.csv", "plant.csv", "can.log", "events.jsonl"):
        with open(os.path.join(p, name), "rb") as fp, open(os.path.join(a, name), "rb") as fa:
            assert fp.read() == fa.read(), name


def test_the_twins_timing_constants_are_the_images():
    """The Python twin's setup time, reply latency and byte time, measured on the image:
    the first OCR1A write (Timer1 restarted right after it: the pulse phase), the first
    byte of an ACK after the pulse it reports, and the runner's 8N1 byte time."""
    need_avr()
    import glob

    from firmware.brake import protocol as P
    from sim_plant.serial_line import BYTE_NS
    from sim_plant.brake_emulator import REPLY_US, SETUP_US

    elf = sorted(glob.glob(os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                        "build", "arduino_brake*", "arduino_brake.elf")))
    if not elf:
        from host import brake_build

        elf = [str(brake_build.build().elf)]
    b = AvrBoard(image=elf[0], boot_delay_us=0)
    try:
        t = 0
        for t in range(1000, 60000, 1000):
            b.advance(t)
            b.drain()
            if t == 10000:
                b.feed(P.encode(P.T_ENGAGE, 1, b""))
        u = b.uart_log
        frames = [i for i in range(len(u) - 9) if u[i][1] == P.START and u[i + 2][1] in (P.T_READY, P.T_ACK)]
        ready, ack = frames[0], frames[1]
        board_us = lambda i: int.from_bytes(bytes(x for _, x in u[i + 4 + 1:i + 4 + 5]), "little")
        ready_board = int.from_bytes(bytes(x for _, x in u[ready + 6:ready + 10]), "little")
        setup_us = b.ocr_writes[0] / 16.0
        # the pulse the ACK reports, on the host's time: the board's clock started at setup
        t_act_us = setup_us + board_us(ack) - ready_board
        reply_us = u[ack][0] / 16.0 - t_act_us
    finally:
        b.close()
    print("image: setup %.1f us, reply %.1f us, byte %d cycles" % (setup_us, reply_us, b.cycles_per_byte))
    assert abs(setup_us - SETUP_US) <= 5, setup_us
    assert abs(reply_us - REPLY_US) <= 40, reply_us
    assert abs(b.cycles_per_byte * 1000 // 16 - BYTE_NS) <= 100, b.cycles_per_byte


# servo_stall: a hobby servo has no position feedback, so the real image reports the
# IN_PLACE its model predicts; the controller's brake-stop check sees the flywheel turn on
BRAKE_FAULTS = ["brake_host_silent", "brake_no_ack", "serial_garbage", "serial_vanish", "servo_stall"]


@pytest.fixture(scope="module")
def avr_matrix(tmp_path_factory):
    need_avr()
    from hil.fault_matrix import run_matrix

    return {r["fault"]: r for r in run_matrix(str(tmp_path_factory.mktemp("matrix_avr")), brake_board="avr",
                                                names=BRAKE_FAULTS)}


@pytest.mark.parametrize("name", BRAKE_FAULTS)
def test_brake_faults_of_the_matrix_with_the_avr_board(avr_matrix, name):
    row = avr_matrix[name]
    assert row["recording"], row["recording_detail"]
    assert row["verdict"] == "pass", (name, row["verdict"], row["detected"])


def test_a_stalled_servo_on_the_avr_board_is_caught_by_the_flywheel_not_stopping(avr_matrix):
    """The image still reports IN_PLACE (nothing on the link is wrong): the fault is the
    controller's own, within the brake-stop time of the first brake after the stall."""
    row = avr_matrix["servo_stall"]
    assert row["detected"] == "brake not stopping the flywheel"
    with open(os.path.join(row["folder"], "summary.json")) as f:
        summary = json.load(f)
    assert summary["faults"][0]["brake"] == "none"  # the link saw no fault


def test_the_avr_image_releases_on_its_own_when_the_host_falls_silent(avr_matrix):
    """The image's watchdog, in the loop: the block leaves the gap no sooner than its
    timeout after the host's last byte (earlier, a byte still got through) and within
    the timeout, a pulse and the horn's travel; the controller named the brake link."""
    row = avr_matrix["brake_host_silent"]
    rel = row["board_release"]
    assert row["detected"] == "brake link" and rel is not None, row
    assert 500.0 <= rel["release_ms"] <= rel["release_bound_ms"], rel


def test_the_avr_boards_watchdog_timeout_is_the_sketchs():
    """AvrBoard.host_timeout_us (the fault matrix's bounds) is the default in the
    sketch's header, and the Python twin's."""
    import re

    from sim_plant.brake_emulator import BrakeEmulator

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    with open(os.path.join(root, "firmware", "arduino_brake", "brake_protocol.h")) as f:
        header = int(re.search(r"uint32_t host_timeout_us = (\d+);", f.read()).group(1))
    assert AvrBoard.host_timeout_us == header == BrakeEmulator().host_timeout_us


def test_hil_without_the_runner_is_a_clear_error_and_the_recording_closes(tmp_path, monkeypatch):
    from hil.lockstep import StartUpError, run_lockstep
    from hil.scenario import Scenario
    from sim_plant.avr_board import board as avr_board

    monkeypatch.setattr(avr_board, "RUNNER", tmp_path / "no_runner")
    with pytest.raises(StartUpError, match="--brake-board avr: .*scripts/setup builds it"):
        run_lockstep(Scenario(brake_board="avr", duration_s=0.5), folder=str(tmp_path / "run"), progress=False,
                     plots=False)
    events = (tmp_path / "run" / "events.jsonl").read_text()
    assert '"aborted"' in events and "scripts/setup" in events


def test_avr_board_runs_in_both_clocks_and_its_folders_say_so():
    """Real time too (tests/test_brake_avr_realtime.py); the python board stays the default."""
    from hil.scenario import Scenario

    assert Scenario().brake_board == "python" and Scenario().label().endswith("_s0")
    for clock in ("lockstep", "realtime"):
        sc = Scenario(brake_board="avr", clock=clock).validate()
        assert sc.label().endswith("_s0_avr")


def test_a_simulation_that_dies_mid_run_is_a_clear_error_and_the_recording_closes(tmp_path, monkeypatch):
    need_avr()
    from hil.lockstep import run_lockstep
    from hil.scenario import Scenario

    real = AvrBoard.advance

    def advance(self, now_us):  # the simulator process dies 0.8 s after the board booted
        if self._proc is not None and self.t_us > self._run_t + 800000:
            self._proc.proc.kill()
        return real(self, now_us)

    monkeypatch.setattr(AvrBoard, "advance", advance)
    with pytest.raises(AvrBoardError, match="the simulated brake board failed"):
        run_lockstep(Scenario(brake_board="avr", duration_s=2.0), folder=str(tmp_path / "run"), progress=False,
                     plots=False)
    events = [json.loads(ln) for ln in (tmp_path / "run" / "events.jsonl").read_text().splitlines()]
    assert events[-1]["kind"] == "aborted" and "AvrBoardError" in events[-1]["error"]
    assert len((tmp_path / "run" / "ticks.csv").read_text().splitlines()) > 100  # the ticks so far are kept
