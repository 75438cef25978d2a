"""The analysis commands: simulate, fixed-points, stability, figures (robbit/commands/)."""
import argparse
import json
import os

import numpy as np
import pytest

from robbit.cli import build_parser, main as cli_main


def _run(argv, capsys):
    rc = cli_main(argv)
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_simulate_json_fields(capsys):
    rc, out, _ = _run(["simulate", "--model", "reduced", "--flywheel-torque-Nm", "0.3", "--impulse-limit-Nms", "0.05",
                       "--duration-s", "4", "--resume-mode", "pause", "--json"], capsys)
    assert rc == 0
    d = json.loads(out)
    for key in ("mean_speed_m_per_s", "impulse_per_distance_Ns", "hops", "gait_period_s"):
        assert key in d
    assert d["flywheel_torque_Nm"] == 0.3 and d["impulse_limit_Nms"] == 0.05 and d["resume"] == "pause"
    assert d["hops"] > 0 and d["mean_speed_m_per_s"] > 0


@pytest.mark.parametrize("argv", [
    ["simulate", "--flywheel-torque-Nm", "-1"], ["simulate", "--impulse-limit-Nms", "abc"], ["simulate", "--duration-s", "0"],
    ["simulate", "--resume-mode", "never"], ["fixed-points", "--grid", "1", "--out", "x"],
])
def test_out_of_range_arguments_are_rejected(argv, capsys):
    with pytest.raises(SystemExit) as e:
        cli_main(argv)
    assert e.value.code == 2
    assert "error" in capsys.readouterr().err


def test_fixed_points_then_stability_then_figures(tmp_path, capsys):
    d = str(tmp_path)
    rc, out, err = _run(["fixed-points", "--grid", "6", "--out", d, "--json"], capsys)
    assert rc == 0 and "fixed points" in err
    s = json.loads(out)
    assert s["grid"] == [6, 6] and s["fixed_points"] > 0 and s["max_residual"] < 1e-9
    rc, out, _ = _run(["stability", "--in", d, "--cycles", "40", "--json"], capsys)
    assert rc == 0
    assert "unstable_converge_to" in json.loads(out)
    with np.load(os.path.join(d, "fixed_points.npz")) as f:
        assert "unstable_class" in f.files and "eig" in f.files
    rc, out, err = _run(["figures", "--in", d, "--out", d, "--sub", "3", "--duration-s", "2", "--sweep-grid", "4",
                         "--fig12-grid", "2"], capsys)
    assert rc == 0
    # issue 28 item 17: tables with units, not dicts and numpy reprs
    assert "{" not in err and "np.float64" not in err and "speed to 1 m [m/s]" in err, err
    pngs = [p for p in out.split() if p.endswith(".png")]
    names = sorted(os.path.basename(p) for p in pngs)
    assert names == sorted(["fig4a_torque.png", "fig4b_impulse.png", "fig5a_stability.png", "fig5b_trajectory_types.png",
                            "fig7_reduced_speed_vs_impulse.png", "fig7_speed_vs_impulse.png", "fig3_shapes.png",
                            "fig12_hil_speed_vs_impulse.png"]), names
    assert all(os.path.getsize(p) > 1000 for p in pngs)
    with open(os.path.join(d, "fig12.json")) as f:
        hil = json.load(f)
    assert len(hil) == 4 and all(r["hops"] >= 1 for r in hil)
    with np.load(os.path.join(d, "performance.npz")) as f:
        assert f["mean_speed_m_per_s"].size == f["T_Nm"].size > 0


def test_stability_without_input_is_a_clear_error(tmp_path, capsys):
    rc, _, err = _run(["stability", "--in", str(tmp_path)], capsys)
    assert rc == 2 and "fixed_points.npz" in err


_CORRUPT = [b"PK\x03\x04 truncated", b"", b"not an archive at all\n"]


@pytest.mark.parametrize("command, content", [(["stability", "--in"], c) for c in _CORRUPT + ["npz-without-eig"]]
                         + [(["figures", "--out", "OUT", "--in"], c) for c in _CORRUPT])
def test_a_corrupt_fixed_points_file_is_one_clear_line(tmp_path, capsys, content, command):
    """Regression (issue 28, item 11): a corrupt fixed_points.npz printed a BadZipFile traceback."""
    path = tmp_path / "fixed_points.npz"
    if content == "npz-without-eig":
        np.savez(path, other=np.zeros(2))
    else:
        path.write_bytes(content)
    argv = [str(tmp_path / "out") if w == "OUT" else w for w in command] + [str(tmp_path)]
    rc, out, err = _run(argv, capsys)
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and "fixed_points.npz" in err and "robbit fixed-points --out" in err, err


def test_each_analysis_command_has_its_own_module():
    import importlib

    for name in ("simulate", "fixed_points", "stability", "figures"):
        mod = importlib.import_module("robbit.commands." + name)
        sub = argparse.ArgumentParser().add_subparsers(dest="command")
        mod.add_parsers(sub)
        assert list(sub.choices) == [name.replace("_", "-")]
    ap = build_parser()
    for cmd in (["simulate"], ["fixed-points", "--out", "x"], ["stability", "--in", "x"], ["figures", "--out", "x"]):
        args = ap.parse_args(cmd)
        assert callable(args.func)


def test_summary_lines_flatten_nested_results_and_round_floats():
    from robbit.commands.fixed_points import _lines

    s = {"stable": 3, "elapsed_s": 12.576518, "demand": {"mu": 1.0, "all": {"median": 1.026820154}}}
    assert list(_lines(s)) == [("stable", 3), ("elapsed_s", "12.58"), ("demand.mu", "1"),
                               ("demand.all.median", "1.027")]


def test_simulate_full_takes_mu(capsys):
    """Issue 26: --mu sets the full model's friction (mu = 100: rolls without slip)."""
    argv = ["simulate", "--model", "full", "--flywheel-torque-Nm", "0.181694", "--impulse-limit-Nms", "0.048058",
            "--duration-s", "20", "--json"]
    rc, out, _ = _run(argv + ["--mu", "100"], capsys)
    assert rc == 0
    d = json.loads(out)
    assert d["mu"] == 100.0 and d["mean_speed_m_per_s"] == pytest.approx(0.0647, abs=1e-3)
    rc, out, _ = _run(argv, capsys)
    assert rc == 0 and json.loads(out)["mu"] == 1.0  # Table I's


@pytest.mark.parametrize("argv, says", [
    (["simulate", "--model", "reduced", "--mu", "2"], "--model full"),
    (["simulate", "--model", "full", "--failed-brake", "sequential"], "--model reduced"),
])
def test_simulate_options_of_the_other_model_are_refused(argv, says, capsys):
    rc, out, err = _run(argv, capsys)
    assert rc != 0 and says in err and "Traceback" not in err


def test_simulate_mu_out_of_range_is_rejected(capsys):
    with pytest.raises(SystemExit) as e:
        cli_main(["simulate", "--model", "full", "--mu", "-1"])
    assert e.value.code == 2 and "friction coefficient mu" in capsys.readouterr().err
