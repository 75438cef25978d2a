"""``robbit hil`` (robbit/commands/hil.py): JSON output, and bad arguments refused with
exit status 2, a message naming the option with its unit or range, and no run folder."""

import json
import os

import pytest

from tests.support.runs import run_cli


def test_json_output_names_the_folder_and_the_summary(tmp_path, capsys):
    out_root = tmp_path / "runs"
    rc, out, _ = run_cli(["hil", "--duration-s", "1.5", "--seed", "3", "--out", str(out_root), "--json",
                          "--no-plots"], capsys)
    assert rc == 0
    doc = json.loads(out)
    assert set(doc) == {"folder", "summary"}
    folder = doc["folder"]
    assert os.path.dirname(folder) == str(out_root) and os.path.isdir(folder)
    with open(os.path.join(folder, "summary.json"), encoding="utf-8") as f:
        assert json.load(f) == doc["summary"]
    s = doc["summary"]
    assert s["seed"] == 3 and s["duration_s"] == pytest.approx(1.5)
    assert s["hops"] >= 1 and s["clock"] == "lockstep" and s["runtime"] == "cpython"
    assert not [n for n in os.listdir(folder) if n.endswith(".png")]  # --no-plots honoured


def test_defaults_are_the_papers_experiment_and_its_gait_period(tmp_path, capsys):
    # no control options: T = 0.16 Nm motor torque (0.384 Nm at the flywheel through the
    # 2.4 gear), dzeta_lim = 0.059 Nms, 6 s; the robot's gait period is "around 0.3 s"
    rc, out, _ = run_cli(["hil", "--out", str(tmp_path), "--json", "--no-plots"], capsys)
    assert rc == 0
    s = json.loads(out)["summary"]
    assert s["motor_torque_Nm"] == 0.16 and s["flywheel_torque_Nm"] == pytest.approx(0.384)
    assert s["impulse_limit_Nms"] == 0.059 and s["duration_s"] == pytest.approx(6.0)
    assert 0.25 <= s["gait_period_s"] <= 0.35, s["gait_period_s"]
    assert s["window_cycles"] >= 5 and s["faults"] == []
    assert s["hops"] >= s["window_cycles"]


def test_plain_output_is_a_table(tmp_path, capsys):
    rc, out, _ = run_cli(["hil", "--duration-s", "0.5", "--out", str(tmp_path), "--no-plots"], capsys)
    assert rc == 0
    labels = [line.split("  ")[0] for line in out.splitlines()]
    for label in ("run folder", "mean speed (2nd half)", "hops", "impulse limit", "faults", "wall time"):
        assert label in labels


# (argv, words the message must contain: the option and its unit / range)
BAD = [
    (["--duration-s", "-1"], ["duration", "s", "[0.01, 600.0]"]),
    (["--duration-s", "nan"], ["duration", "s"]),
    (["--runtime", "pypy"], ["--runtime", "cpython", "board", "micropython"]),
    (["--clock", "wall"], ["--clock", "lockstep", "realtime"]),
    (["--runtime", "micropython", "--clock", "realtime"], ["--runtime", "lock-step only", "--clock lockstep"]),
    (["--motor-torque-Nm", "0.5"], ["torque", "Nm", "limit"]),
    (["--motor-torque-Nm", "1.5"], ["torque", "Nm", "[0.0, 1.0]"]),
    (["--motor-torque-Nm", "-0.1"], ["torque", "Nm"]),
    (["--motor-torque-Nm", "abc"], ["--motor-torque-Nm"]),
    (["--impulse-limit-Nms", "0"], ["impulse_limit", "Nms", "[0.001, 0.2]"]),
    (["--latency-ms", "60"], ["latency", "ms", "[0.0, 50.0]"]),
    (["--seed", "-1"], ["seed", ">= 0"]),
    (["--shape", "square"], ["shape", "disc", "ellipse"]),
    (["--shape", "ellipse:0.1"], ["shape", "SEMI_X_M,SEMI_Y_M"]),
    (["--shape", "ellipse:0.1,abc"], ["shape", "abc"]),
    (["--shape", "disc:0.2,0.3"], ["shape", "a_m", "R_m"]),  # CoM outside the foot
    (["--shape", "ellipse:0.1,0.05,0.2,0"], ["shape", "CoM"]),
    (["--shape", "ellipse:-0.1,0.05"], ["shape"]),
]


@pytest.mark.parametrize("argv, words", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_arguments_exit_2_naming_the_option_and_write_no_folder(tmp_path, capsys, argv, words):
    out_root = tmp_path / "runs"
    rc, out, err = run_cli(["hil"] + argv + ["--out", str(out_root), "--no-plots"], capsys)
    assert rc == 2
    assert out == ""
    for w in words:
        assert w in err, (w, err)
    assert "Traceback" not in err
    assert not out_root.exists() or not list(out_root.iterdir())


def test_list_faults_lists_the_injectable_faults(capsys):
    from hil.faults import FAULTS

    rc, out, _ = run_cli(["hil", "--list-faults"], capsys)
    assert rc == 0
    listed = [line.split()[0] for line in out.splitlines() if line.strip() and not line[0].isspace()]  # wrapped
    assert listed == sorted(FAULTS) and listed


def test_unknown_fault_name_is_refused(tmp_path, capsys):
    out_root = tmp_path / "runs"
    rc, _, err = run_cli(["hil", "--fault", "no_such_fault", "--duration-s", "0.2", "--out", str(out_root),
                          "--no-plots"], capsys)
    assert rc == 2 and "no_such_fault" in err and "fault" in err
    assert not out_root.exists() or not list(out_root.iterdir())
