"""`robbit report`: a run folder read back in one time base, checked against what the
run itself recorded (ticks, hops, summary) and against python-can's own log reader."""

import json
import os
import re

import pytest

from hil.run_report import RunFolder, decode_brake_log, transitions
from robbit.cli import main


def test_report_names_states_and_decodes_every_brake_command(hil_run_folder, capsys, tmp_path):
    out = tmp_path / "rep"
    assert main(["report", hil_run_folder, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "CHARGE  0x0137  none" in text and "BRAKE" in text  # names, statusword in hex
    with open(os.path.join(hil_run_folder, "summary.json")) as f:
        summary = json.load(f)
    run = RunFolder(hil_run_folder)
    frames, counters = run.brake_frames()
    engages = [f for f in frames if f["type"] == "ENGAGE" and f["dir"] == "host->board"]
    # a brake command in the run's last ~0.1 s has no time left for its hop
    assert len(engages) == summary["brake_commands"] >= summary["hops"] >= len(engages) - 1 > 0
    # one time base: each ENGAGE goes out on the tick that entered BRAKE
    brake_in = [t for t, st, _, _ in transitions(run.ticks) if st == "BRAKE"]
    assert len(brake_in) == len(engages)
    for e, t in zip(engages, brake_in):
        assert abs(e["t_s"] - t) < 1.5e-3
    assert all(c["crc_errors"] == 0 for c in counters.values())
    rep = json.loads((out / "report.json").read_text())
    assert rep["hop_impulses_transferred_Nms"] == pytest.approx(summary["hop_impulses_Nms"], abs=1e-6)
    assert (out / "report.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len((out / "brake_link.txt").read_text().splitlines()) == len(frames) + 1


def test_can_log_is_in_the_same_time_base(hil_run_folder):
    run = RunFolder(hil_run_folder)
    frames = run.can_frames()  # read by python-can's CanutilsLogReader
    assert frames
    # the first RPDO1 with a non-zero current is the controller's first tick: t = 0
    first = next(f for f in frames if f[2] == 0x201 and int.from_bytes(f[3][2:4], "little", signed=True) != 0)
    assert abs(first[0]) < 1.5e-3


def test_report_of_a_faulted_run_names_the_fault(tmp_path, capsys):
    out = tmp_path / "hil"
    assert main(["hil", "--duration-s", "2", "--out", str(out), "--no-plots", "--fault", "drive_emcy"]) in (0, 6)
    capsys.readouterr()
    (folder,) = [os.path.join(out, d) for d in os.listdir(out)]
    assert main(["report", folder, "--no-plots"]) == 0
    text = capsys.readouterr().out
    assert "faults       drive fault at " in text
    assert "FAULT" in text and "drive fault" in text


def test_brake_decoder_resynchronises_after_garbage(tmp_path):
    from firmware.brake import protocol as bp

    log = tmp_path / "brake_link.log"
    frame = bp.encode(bp.T_ACK, 7, bytes([bp.T_ENGAGE, 0x10, 0x27, 0, 0]))
    log.write_text("1000 rx 00ff%s\n2000 rx %s\n3000 rx %s\n" % (frame[:3].hex(), frame[3:].hex(), frame.hex()))
    frames, counters = decode_brake_log(str(log))
    # garbage skipped; a frame split over two reads counts when its last byte came
    assert [(f["type"], f["t_s"], f["seq"]) for f in frames] == [("ACK", 0.002, 7), ("ACK", 0.003, 7)]
    assert frames[0]["fields"] == "of ENGAGE, board 10000 us"
    assert counters["board->host"]["skipped_bytes"] == 2


@pytest.mark.parametrize("make, words", [
    (lambda p: p, "has no ticks.csv"),
    (lambda p: (p / "f").write_text("x") and p / "f", "is not a folder"),
    (lambda p: p / "missing", "is not a folder"),
])
def test_report_of_no_run_folder_is_one_line(tmp_path, capsys, make, words):
    assert main(["report", str(make(tmp_path))]) == 2
    err = capsys.readouterr().err
    assert words in err and len(err.strip().splitlines()) == 1


def test_measured_distance_from_tape_or_tracking_is_kept_with_the_run(hil_run_folder, tmp_path, capsys):
    track = tmp_path / "track.csv"
    track.write_text("t_s,x_m,y_m,phi_rad\n" + "".join("%.1f,%.3f,0.1,0\n" % (t / 10, 0.25 * t / 10)
                                                     for t in range(0, 21)))  # the run's 2 s
    assert main(["report", hil_run_folder, "--tracking-csv", str(track), "--no-plots"]) == 0
    out = capsys.readouterr().out
    assert "distance     0.500 m (measured: tracking track.csv)" in out
    assert "Fig. 12 point  speed 0.250 m/s" in out  # over whole cycles of the second half
    assert json.loads(open(os.path.join(hil_run_folder, "measured.json")).read())["distance_m"] == 0.5
    assert os.path.exists(os.path.join(hil_run_folder, "tracking.csv"))
    assert main(["report", hil_run_folder, "--no-plots"]) == 0  # kept for the next look
    assert "(measured: tracking track.csv)" in capsys.readouterr().out
    assert main(["report", hil_run_folder, "--distance-m", "0.8", "--no-plots"]) == 0
    assert "distance     0.800 m (measured: tape)" in capsys.readouterr().out
    os.remove(os.path.join(hil_run_folder, "measured.json"))
    track.write_text("t_s,x_m\n0,1\n")
    assert main(["report", hil_run_folder, "--tracking-csv", str(track)]) == 2
    assert "needs a header t_s,x_m,y_m,phi_rad" in capsys.readouterr().err


def test_a_measured_run_is_a_point_of_the_fig12_analogue(hil_run_folder, tmp_path, capsys):
    # the HIL plant's own trajectory as the "tracking": the point must match the summary
    import csv

    with open(os.path.join(hil_run_folder, "plant.csv")) as f:
        rows = list(csv.DictReader(f))
    track = tmp_path / "track.csv"
    with open(track, "w") as f:
        f.write("t_s,x_m,y_m,phi_rad\n")
        for r in rows:  # lock-step plant.csv is already in the report's time base
            f.write("%s,%s,%s,%s\n" % (r["t_s"], r["x_m"], r["y_m"], r["phi_rad"]))
    out = tmp_path / "rep"
    try:
        assert main(["report", hil_run_folder, "--tracking-csv", str(track), "--out", str(out),
                     "--compare-hil", hil_run_folder]) == 0
    finally:
        os.remove(os.path.join(hil_run_folder, "measured.json"))
        os.remove(os.path.join(hil_run_folder, "tracking.csv"))
    assert (out / "fig11_cycles.png").read_bytes()[:4] == b"\x89PNG"
    assert re.search(r"Fig\. 11 +[1-9]\d* tracked cycles", (out / "report.txt").read_text())
    point = json.loads((out / "report.json").read_text())["experiment_point"]
    with open(os.path.join(hil_run_folder, "summary.json")) as f:
        summary = json.load(f)
    # the same trajectory; the simulation's window runs from engagement to engagement, the
    # experiment's from brake command to brake command (the engagement is not observed)
    assert point["mean_speed_m_per_s"] == pytest.approx(summary["mean_speed_m_per_s"], rel=0.15)
    assert point["impulse_per_distance_Ns"] > 0
    assert (out / "fig12_point.png").read_bytes()[:4] == b"\x89PNG"
    assert "Fig. 12 point  speed" in capsys.readouterr().out


def test_figures_refuse_an_experiment_without_a_measurement_before_computing(hil_run_folder, tmp_path, capsys):
    assert main(["figures", "--out", str(tmp_path / "f"), "--experiment", hil_run_folder]) == 2
    assert "has no measured distance; first: robbit report" in capsys.readouterr().err
    assert not (tmp_path / "f").exists()


def test_experiment_points_are_drawn_in_the_fig12_analogue(tmp_path):
    from hil.plots import plot_speed_vs_impulse

    path = plot_speed_vs_impulse([{"mean_speed_m_per_s": 0.27, "impulse_per_distance_Ns": 0.46, "torque_Nm": 0.16}],
                                 str(tmp_path / "f.png"), experiments=[{"mean_speed_m_per_s": 0.25,
                                                                         "impulse_per_distance_Ns": 0.5}])
    assert open(path, "rb").read(4) == b"\x89PNG"
