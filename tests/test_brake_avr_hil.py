"""The brake board's AVR image in the HIL (``--brake-board avr``): deterministic runs,
tracking the Python board, the brake faults of the fault matrix, and failures of the
simulation as clear errors with the recording closed. Skips like tests/test_brake_avr.py
without the toolchain, fails under CI."""

import json
import os

import pytest

from sim_plant.avr_board import AvrBoard, AvrBoardError
from tests.test_brake_avr import need_avr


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
    """Same hops within the servo's resolution (one 20 ms pulse period) while the two
    gaits have not parted: the AVR board's bytes take their line time and its pulses
    their own Timer1 phase, a fraction of a millisecond per command that the hopping
    amplifies over several hops (see benchmarks/README.md). With the experiment's motor
    torque (0.384 Nm at the flywheel, issue 12) the gait is quicker and parts at the third
    hop (0.860 s against 0.982 s measured), so the first two are compared."""
    (p, sp), (a, sa) = hil_runs["python"], hil_runs["avr"]
    hp, ha = _hops(p), _hops(a)
    assert abs(len(hp) - len(ha)) <= 1 and len(hp) >= 8
    for (tp, ip), (ta, ia) in list(zip(hp, ha))[:2]:
        assert abs(tp - ta) <= 0.020, (tp, ta)
        assert abs(ip - ia) <= 0.02 * ip, (ip, ia)
    assert abs(sp["impulse_error_median_Nms"] - sa["impulse_error_median_Nms"]) <= 0.001
    assert sa["faults"] == [] and sp["faults"] == []


# servo_stall: a hobby servo has no position feedback, so the real image reports the
# IN_PLACE its model predicts; the controller's brake-stop check sees the flywheel turn on
BRAKE_FAULTS = ["brake_no_ack", "serial_garbage", "serial_vanish", "servo_stall"]


@pytest.fixture(scope="module")
def avr_matrix(tmp_path_factory):
    need_avr()
    from hil.fault_matrix import run_matrix

    return {r["fault"]: r for r in run_matrix(str(tmp_path_factory.mktemp("matrix_avr")), brake_board="avr",
                                                names=["brake_no_ack", "serial_garbage", "serial_vanish",
                                                       "servo_stall"])}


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
