"""`robbit sweep` smoke tests (tiny grids, short runs)."""
import argparse
import json
import os
import sys

import numpy as np
import pytest

from robbit.commands import sweep as cmd
from analysis.sweep import read_csv


def run_cli(argv):
    ap = argparse.ArgumentParser(prog="robbit")
    cmd.add_parsers(ap.add_subparsers(dest="command"))
    args = ap.parse_args(["sweep"] + argv)
    return args.func(args)


def test_cli_box_smoke(tmp_path, capsys):
    out = str(tmp_path / "box")
    rc = run_cli(["--grid", "2", "--duration-s", "0.5", "--out", out, "--controls", "box", "--workers", "0",
                  "--no-progress", "--json"])
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert s["n_controls"] == 4 and s["chunks"] == 1 and s["ran_chunks"] == 1
    rows = read_csv(os.path.join(out, "sweep.csv"))
    assert sorted(set(rows["T_Nm"])) == [0.1, 0.3]
    assert sorted(set(rows["dzeta_lim_Nms"])) == [0.04, 0.07]
    for f in ("sweep.npz", "fig7_speed_vs_impulse.png", "fig3_shapes.png", "summary.json"):
        assert os.path.isfile(os.path.join(out, f)), f
    # a rerun resumes: nothing left to run
    assert run_cli(["--grid", "2", "--duration-s", "0.5", "--out", out, "--controls", "box", "--workers", "0",
                    "--no-progress", "--json", "--no-figures"]) == 0
    s2 = json.loads(capsys.readouterr().out)
    assert s2["ran_chunks"] == 0 and s2["reused_chunks"] == 1


def test_cli_fixed_points_smoke(tmp_path, capsys):
    out = str(tmp_path / "fp")
    rc = run_cli(["--grid", "2", "--duration-s", "0.5", "--dt-s", "2e-4", "--out", out, "--no-progress",
                  "--no-fig3"])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "fixed-points" in text and "m/s" in text and "Ns" in text
    with open(os.path.join(out, "summary.json")) as f:
        s = json.load(f)
    assert s["n_controls"] + s["skipped_no_fixed_point"] == 4
    assert os.path.isfile(os.path.join(out, "fixed_points.npz"))
    rows = read_csv(os.path.join(out, "sweep.csv"))
    assert np.all(np.isfinite(rows["max_abs_eig"]))
    assert s["reduced_vs_full_speed"]["available"] is True
    assert "reduced_mean_speed_m_per_s" in rows


def test_cli_fixed_points_unavailable_is_a_clear_error(tmp_path, monkeypatch, capsys):
    import analysis
    monkeypatch.setitem(sys.modules, "analysis.fixed_points", None)
    monkeypatch.delattr(analysis, "fixed_points", raising=False)
    rc = run_cli(["--grid", "2", "--duration-s", "0.2", "--out", str(tmp_path / "x"), "--no-progress"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "fixed-point controls need analysis.fixed_points" in err and "--controls box" in err


def test_cli_mismatched_out_folder_is_a_clear_error(tmp_path, capsys):
    out = str(tmp_path / "m")
    base = ["--grid", "2", "--out", out, "--controls", "box", "--workers", "0", "--no-progress", "--no-figures"]
    assert run_cli(base + ["--duration-s", "0.2"]) == 0
    assert run_cli(base + ["--duration-s", "0.3"]) == 2
    assert "different sweep" in capsys.readouterr().err
    assert run_cli(base + ["--duration-s", "0.3", "--overwrite"]) == 0


@pytest.mark.parametrize("argv", [["--grid", "0"], ["--duration-s", "-1"], ["--dt-s", "abc"],
                                  ["--controls", "random"], ["--workers", "-2"]])
def test_cli_rejects_bad_arguments(argv, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        run_cli(["--out", str(tmp_path)] + argv)
    assert e.value.code == 2
    assert "error" in capsys.readouterr().err
