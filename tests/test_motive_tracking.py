"""OptiTrack Motive's CSV export as the lab has it (issue 24): read as the robot's planar
pose, its clock aligned to the controller's on the brake engagements, and used by
``robbit report RUN --tracking-motive FILE`` for the run's measured speed.

The takes are written in Motive's own layout (Motive's manual, "Data Export: CSV";
the header rows of a real format-1.23 export, ropensci/pathviewr
``inst/extdata/pathviewr_motive_example_data.csv``: a metadata row, an empty row, the
Type, Name, ID and Rotation/Position rows, then ``Frame,Time (Seconds),X,Y,Z,W,X,Y,Z,``
and empty cells where a body was lost) from a lock-step HIL run's plant.csv (250 Hz),
on a clock offset from the controller's, with noise and lost frames.
"""

import csv
import json
import math
import os
import random

import pytest

from analysis.tracking.align import AlignError, align_take, engagements
from analysis.tracking.motive import AxisMapping, MotiveError, read_motive_csv, write_motive_csv
from hil.run_report import interpolate, read_pose_csv, read_ticks
from robbit.cli import main

OFFSET_S = -1.2345  # the controller's clock when Motive's take starts: the take starts 1.2 s before the run
MAPPING = AxisMapping(rigid_body="robbit", forward_axis="-Z", up_axis="+Y", phi_sign=-1)
LAB_TOML = '[tracking]\nrigid_body = "robbit"\nforward_axis = "-Z"\nup_axis = "+Y"\nphi_sign = -1\n'


def _hil(out, *extra):
    assert main(["hil", "--duration", "4", "--out", str(out), "--no-plots", *extra]) == 0
    (folder,) = [os.path.join(out, d) for d in os.listdir(out)]
    return folder


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return _hil(tmp_path_factory.mktemp("hil"))


def _take(folder, path, offset_s=OFFSET_S, mapping=MAPPING, seed=1, noise=True, units="Meters"):
    """A Motive take of ``folder``'s plant truth (250 Hz, t_motive = t_controller -
    ``offset_s``), 1.2 s of rest before the run and 0.5 s after, Gaussian noise (0.2 mm,
    1 mrad), 2 % of the frames lost at random and a burst of 15; the lost frame indices."""
    pose = read_pose_csv(os.path.join(folder, "plant.csv"))
    rng = random.Random(seed)
    n = int((pose["t_s"][-1] - offset_s + 0.5) * 250)
    tm = [k / 250.0 for k in range(n)]

    def at(col, t):
        return interpolate(pose["t_s"], pose[col], min(max(t + offset_s, pose["t_s"][0]), pose["t_s"][-1]))

    sd = (2e-4, 1e-3) if noise else (0.0, 0.0)
    x = [at("x_m", t) + rng.gauss(0, sd[0]) for t in tm]
    y = [at("y_m", t) + rng.gauss(0, sd[0]) for t in tm]
    phi = [at("phi_rad", t) + rng.gauss(0, sd[1]) for t in tm]
    lost = sorted(set(rng.sample(range(n), n // 50)) | set(range(n // 2, n // 2 + 15)))
    write_motive_csv(str(path), tm, x, y, phi, mapping=mapping, lost=lost, take_name="robbit_take_001",
                     units=units, depth_m=0.35)
    return tm, lost


def test_the_parser_recovers_x_y_phi_and_leaves_lost_frames_empty(run, tmp_path):
    path = tmp_path / "take.csv"
    tm, lost = _take(run, path, noise=False)
    take = read_motive_csv(str(path), MAPPING)
    assert take.rate_hz == 250.0 and take.header["Take Name"] == "robbit_take_001" and take.body == "robbit"
    assert len(take.t_s) == len(tm) and take.lost == len(lost)
    assert all(math.isnan(take.x_m[k]) for k in lost)
    pose = read_pose_csv(os.path.join(run, "plant.csv"))
    worst = [0.0, 0.0, 0.0]
    for t, x, y, phi in zip(take.t_s, take.x_m, take.y_m, take.phi_rad):
        tc = t + OFFSET_S
        if math.isnan(x) or not 0 <= tc <= pose["t_s"][-1]:
            continue
        want = [interpolate(pose["t_s"], pose[c], tc) for c in ("x_m", "y_m", "phi_rad")]
        worst = [max(w, abs(a - b)) for w, a, b in zip(worst, (x, y, phi), want)]
    assert worst[0] < 2e-6 and worst[1] < 2e-6 and worst[2] < 2e-5, worst  # the file's 6 decimals


def test_millimetres_as_the_header_says_are_read_as_metres(run, tmp_path):
    m, mm = tmp_path / "m.csv", tmp_path / "mm.csv"
    _take(run, m, noise=False)
    _take(run, mm, noise=False, units="Millimeters")
    a, b = read_motive_csv(str(m), MAPPING), read_motive_csv(str(mm), MAPPING)
    assert b.units_m == 0.001
    pairs = [(p, q) for p, q in zip(a.x_m, b.x_m) if not math.isnan(p)]
    assert max(abs(p - q) for p, q in pairs) < 1e-5


def test_a_real_exports_layout_with_several_bodies_is_read_by_name(tmp_path):
    """Three rigid bodies with GUID IDs and a Mean Marker Error column each, as the real
    export has them; one body lost in one frame (its eight cells empty)."""
    guid = ("9E207518D8A311E969D7AB6B1FACE49B", "B88E118D8A411E969D7AB6B1FACE49B", "CDF1C735D8A411E969D7AB6B1FACE49B")
    names = ("wand", "robbit", "table")
    rows = [["Format Version", "1.23", "Take Name", "lab_take", "Take Notes", "", "Capture Frame Rate", "250.000000",
             "Export Frame Rate", "250.000000", "Capture Start Time", "2024-03-07 04.30.02.695 PM",
             "Total Frames in Take", "3", "Total Exported Frames", "3", "Rotation Type", "Quaternion",
             "Length Units", "Meters", "Coordinate Space", "Global"], [],
            ["", "Type"] + ["Rigid Body"] * 24, ["", "Name"] + [n for n in names for _ in range(8)],
            ["", "ID"] + [g for g in guid for _ in range(8)],
            ["", ""] + (["Rotation"] * 4 + ["Position"] * 3 + ["Mean Marker Error"]) * 3,
            ["Frame", "Time (Seconds)"] + ["X", "Y", "Z", "W", "X", "Y", "Z", ""] * 3]
    s = math.sin(0.05)  # robbit: turned 0.1 rad about +Z (forward +X, up +Y)
    other = ["0.1", "-0.9", "0.1", "0.1", "0.14", "0.16", "2.0", "0.0001"]
    for k in range(3):
        body = ["0", "0", "%.6f" % s, "%.6f" % math.cos(0.05), "%.6f" % (0.5 + 0.01 * k), "0.1", "0.2", "0.0002"]
        rows.append([str(7221 + k), "%.3f" % (28.884 + k * 0.004)] + other + (body if k != 1 else [""] * 8) + other)
    path = tmp_path / "lab_take.csv"
    with open(path, "w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows(rows)
    take = read_motive_csv(str(path))
    assert take.frame == [7221, 7222, 7223] and take.t_s[0] == pytest.approx(28.884)
    assert take.x_m[0] == pytest.approx(0.5) and math.isnan(take.x_m[1]) and take.x_m[2] == pytest.approx(0.52)
    assert take.y_m[0] == pytest.approx(0.1) and take.phi_rad[0] == pytest.approx(0.1, abs=1e-5)
    with pytest.raises(MotiveError, match=r"no rigid body named 'robot'; its rigid bodies: robbit, table, wand"):
        read_motive_csv(str(path), AxisMapping(rigid_body="robot"))


def test_the_alignment_recovers_the_offset_and_reports_its_residual(run, tmp_path):
    path = tmp_path / "take.csv"
    _take(run, path)
    ticks = read_ticks(os.path.join(run, "ticks.csv"))
    events = engagements(ticks["t_s"], ticks["velocity_rpm"], ticks["brake"])
    take = read_motive_csv(str(path), MAPPING)
    a = align_take(events, take.t_s, take.phi_rad)
    # within 2 ms: the drive reports the flywheel's collapse about 1.5 ms after the body's jump
    assert a.offset_s == pytest.approx(OFFSET_S, abs=2e-3)
    assert 0 < a.residual_ms < 1.5 and a.pairs >= 0.8 * len(events) >= 8
    assert "residual %.2f ms RMS" % a.residual_ms in a.line()
    drifted = align_take(events, take.t_s, take.phi_rad, drift=True)
    assert abs(drifted.drift) < 5e-4 and drifted.controller_t(3.0) == pytest.approx(a.controller_t(3.0), abs=2e-3)


def test_a_take_of_another_run_matches_none_and_says_why(run, tmp_path):
    other = _hil(tmp_path / "other", "--motor-torque-Nm", "0.25", "--seed", "3")
    path = tmp_path / "take.csv"
    _take(other, path)
    ticks = read_ticks(os.path.join(run, "ticks.csv"))
    take = read_motive_csv(str(path), MAPPING)
    with pytest.raises(AlignError, match=r"not this run's take"):
        align_take(engagements(ticks["t_s"], ticks["velocity_rpm"], ticks["brake"]), take.t_s, take.phi_rad)
    with pytest.raises(AlignError, match=r"0 brake engagements"):
        align_take([], take.t_s, take.phi_rad)


def test_report_with_a_motive_take_gives_the_plants_speed(run, tmp_path, capsys):
    take, lab = tmp_path / "Take 2024-03-07 04.30.02 PM.csv", tmp_path / "lab.toml"
    _take(run, take)
    lab.write_text(LAB_TOML)
    truth = tmp_path / "truth.csv"
    with open(os.path.join(run, "plant.csv")) as f, open(truth, "w") as g:
        g.write("t_s,x_m,y_m,phi_rad\n")
        g.writelines("%s,%s,%s,%s\n" % (r["t_s"], r["x_m"], r["y_m"], r["phi_rad"]) for r in csv.DictReader(f))
    try:
        assert main(["report", run, "--tracking-csv", str(truth), "--no-plots", "--out", str(tmp_path / "a")]) == 0
        assert main(["report", run, "--tracking-motive", str(take), "--config", str(lab), "--no-plots",
                     "--out", str(tmp_path / "b")]) == 0
        out = capsys.readouterr().out
        want = json.loads((tmp_path / "a" / "report.json").read_text())["experiment_point"]
        got = json.loads((tmp_path / "b" / "report.json").read_text())["experiment_point"]
        assert got["mean_speed_m_per_s"] == pytest.approx(want["mean_speed_m_per_s"], rel=0.01)
        assert got["impulse_per_distance_Ns"] == pytest.approx(want["impulse_per_distance_Ns"], rel=0.01)
        assert "tracking     Motive Take 2024-03-07 04.30.02 PM.csv, rigid body 'robbit'" in out
        assert "residual" in out and " ms RMS" in out
        record = json.loads(open(os.path.join(run, "motive", "alignment.json")).read())
        assert record["offset_s"] == pytest.approx(OFFSET_S, abs=2e-3) and record["residual_ms"] < 1.5
        assert os.path.exists(os.path.join(run, "motive", take.name))  # the export kept as it came
    finally:
        for name in ("measured.json", "tracking.csv"):
            if os.path.exists(os.path.join(run, name)):
                os.remove(os.path.join(run, name))


def _edit(path, old, new, count=1):
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, count))


def _no_header(p):
    p.write_text("\n".join(p.read_text().splitlines()[7:]) + "\n")


def _rotation_xyz(p):  # an Euler export: Rotation X, Y, Z, no W
    _edit(p, "Rotation Type,Quaternion", "Rotation Type,XYZ")
    rows = [r.split(",") for r in p.read_text().splitlines()]
    p.write_text("\n".join(",".join(r) for r in rows[:2]) + "\n"
                 + "".join(",".join(r[:5] + r[6:]) + "\n" for r in rows[2:]))


def _metres_in_mm(p):  # positions in mm under a header that says Meters
    rows = [r.split(",") for r in p.read_text().splitlines()]
    for r in rows[7:]:
        if r[6]:
            r[6:9] = ["%.3f" % (float(v) * 1000) for v in r[6:9]]
    p.write_text("\n".join(",".join(r) for r in rows) + "\n")


@pytest.mark.parametrize("damage, words", [
    (_no_header, "is not a Motive CSV export: its first row must start with 'Format Version'"),
    (lambda p: _edit(p, ",Name" + ",robbit" * 8, ",Name" + ",robot" * 8),
     "no rigid body named 'robbit'; its rigid bodies: robot (set [tracking] rigid_body in lab.toml)"),
    (lambda p: _edit(p, "Rotation,Rotation,Rotation,Rotation", "Marker,Marker,Marker,Marker"),
     "has no Rotation X, Rotation Y, Rotation Z, Rotation W column"),
    (_rotation_xyz, "Rotation Type is 'XYZ'; export again from Motive with Rotation Type 'Quaternion'"),
    (_metres_in_mm, "the positions are not in the header's Length Units (Meters; mm?)"),
    (lambda p: _edit(p, "Length Units,Meters", "Length Units,Inches"), "Length Units 'Inches' is not one of"),
    (lambda p: _edit(p, "\n300,", "\n300,1.2x,"), "line 308: "),
])
def test_a_malformed_export_is_one_clear_line(run, tmp_path, capsys, damage, words):
    take, lab = tmp_path / "take.csv", tmp_path / "lab.toml"
    _take(run, take)
    lab.write_text(LAB_TOML)
    damage(take)
    assert main(["report", run, "--tracking-motive", str(take), "--config", str(lab), "--no-plots",
                 "--out", str(tmp_path / "rep")]) == 2
    err = capsys.readouterr().err
    assert words in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert not os.path.exists(os.path.join(run, "measured.json"))


def test_a_bad_tracking_section_is_one_line_naming_the_field(run, tmp_path, capsys):
    take, lab = tmp_path / "take.csv", tmp_path / "lab.toml"
    _take(run, take)
    for body, words in (('forward_axis = "Q"', 'tracking.forward_axis must be one of "+X", "-X"'),
                        ('forward_axis = "-Y"', "tracking.forward_axis = -Y and tracking.up_axis = +Y are the same"),
                        ("phi_sign = 0", "tracking.phi_sign = 0 must be +1 or -1"),
                        ("rigid_bdy = 'robbit'", "unknown field tracking.rigid_bdy; did you mean rigid_body?")):
        lab.write_text("[tracking]\n%s\n" % body)
        assert main(["report", run, "--tracking-motive", str(take), "--config", str(lab), "--no-plots"]) == 2
        err = capsys.readouterr().err
        assert words in err and len(err.strip().splitlines()) == 1, err


def test_one_measurement_a_run(run, tmp_path, capsys):
    take = tmp_path / "take.csv"
    _take(run, take)
    assert main(["report", run, "--tracking-motive", str(take), "--distance-m", "1", "--no-plots"]) == 2
    assert "give one of --distance-m, --tracking-csv and --tracking-motive" in capsys.readouterr().err
