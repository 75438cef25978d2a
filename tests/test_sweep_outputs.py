"""Sweep outputs: CSV/npz contents, Fig. 3 trajectories, cube, performance summary."""
import json
import math
import os

import numpy as np
import pytest

from sim_plant.physics import Ellipse, simulate_batch
from analysis.sweep import OUT_KEYS, SweepOptions, read_csv, read_npz, run_sweep
from analysis import cube
from analysis.figures import fig7 as figures
from analysis.sweep.performance import agreement, run_performance
from analysis.sweep.store import atomic_write_bytes, write_csv
from analysis.sweep.trajectory import fig3_shapes, simulate_trajectory


def test_csv_and_npz_hold_every_control(tmp_path):
    T = np.array([0.1, 0.2, 0.3])
    dz = np.array([0.04, 0.055, 0.07])
    eig = np.array([0.5, 0.9, 1.2])
    r = run_sweep(T, dz, SweepOptions(duration_s=0.6), out_dir=str(tmp_path), workers=0, chunk_size=2,
                  progress=False, extra={"max_abs_eig": eig}, meta={"note": "x"})
    rows = read_csv(str(tmp_path / "sweep.csv"))
    with open(tmp_path / "sweep.csv") as f:
        head = f.readline().strip().split(",")
    assert head[:4] == ["index", "T_Nm", "dzeta_lim_Nms", "max_abs_eig"]
    assert set(OUT_KEYS) <= set(head)
    np.testing.assert_array_equal(rows["index"], [0, 1, 2])
    arrays, meta = read_npz(str(tmp_path / "sweep.npz"))
    for k in ("T_Nm", "dzeta_lim_Nms", "max_abs_eig") + OUT_KEYS:
        # 17 significant digits: the CSV round-trips the floats exactly (NaN included)
        np.testing.assert_array_equal(rows[k], r[k], err_msg=k)
        np.testing.assert_array_equal(arrays[k], r[k], err_msg=k)
    assert meta["n_controls"] == 3 and meta["chunks"] == 2 and meta["note"] == "x"
    assert meta["options"]["duration_s"] == 0.6
    assert meta["robot_steps"] == 3 * 3000


def test_write_csv_rejects_ragged_columns(tmp_path):
    with pytest.raises(ValueError, match="rows"):
        write_csv(str(tmp_path / "x.csv"), {"a": [1.0, 2.0], "b": [1.0]})


def test_atomic_write_leaves_old_file_on_failure(tmp_path):
    p = str(tmp_path / "f.bin")
    atomic_write_bytes(p, b"old")
    with pytest.raises(TypeError):
        atomic_write_bytes(p, "not bytes")
    with open(p, "rb") as f:
        assert f.read() == b"old"
    assert os.listdir(tmp_path) == ["f.bin"]


@pytest.mark.parametrize("spec, resume", [(("disc", 0.2, 0.1), "touchdown"),
                                          (("disc", 0.2, 0.1), "pause"),
                                          (("ellipse", 0.1, 0.05, 0.0, 0.0), "touchdown")])
def test_trajectory_controller_matches_simulate_batch(spec, resume):
    o = SweepOptions(duration_s=1.0, resume=resume, shape=spec)
    tr = simulate_trajectory(0.38, 0.052, o, decimate=7)
    from analysis.sweep.options import build_model
    params, shape = build_model(o)
    ref = simulate_batch([0.38], [0.052], duration_s=1.0, resume=resume, shape=shape)
    assert tr["x_final_m"] == pytest.approx(ref["x_final_m"][0], abs=1e-9)
    assert abs(tr["x_final_m"]) > 0.05          # it moved
    assert tr["brake_t_s"].size >= 2
    assert tr["t_s"][0] == 0.0 and tr["t_s"][-1] == pytest.approx(1.0)
    assert np.all(np.diff(tr["t_s"]) > 0)


def test_fig3_shapes_are_the_papers():
    (l0, d), (l1, e1), (l2, e2) = fig3_shapes()
    assert d == ("disc", 0.2, 0.1)
    assert e1[1:3] == pytest.approx((0.15, 0.05)) and e2[1:3] == pytest.approx((0.1, 0.05))
    Ellipse(*e1[1:3])  # constructible by the physics package


def test_cube_eq21_hand_value():
    u = np.array([0.1, 0.5, 1.0])
    mine = cube.cube_impulse_per_distance_Ns(u, 0.87)
    # hand value at u = 1 m/s: g (m l^2 + I_S)(1 - eps) / (2 l sin 45deg), l = 0.2 m
    assert mine[2] / (1 - 0.87) == pytest.approx(9.81 * (1.405 * 0.04 + 3e-3) / (2 * 0.2 * math.sqrt(0.5)))


def test_best_points_and_fit_recover_a_known_restitution():
    u = np.linspace(0.1, 1.0, 40)
    y = cube.cube_impulse_per_distance_Ns(u, 0.6) * np.where(np.arange(40) % 2, 1.0, 3.0)
    eig = np.where(np.arange(40) < 30, 0.5, 1.5)
    best = figures.best_points(u, y, eig, fraction=0.4)
    assert best.any() and not best[30:].any()      # unstable points never in the fit set
    assert np.all(y[best] == cube.cube_impulse_per_distance_Ns(u[best], 0.6))  # the efficient half
    assert cube.fit_epsilon(u[best], y[best]) == pytest.approx(0.6, abs=1e-9)


def test_agreement_figures():
    a = agreement(np.array([1.0, 0.5, 0.2, np.nan]), np.array([1.05, 0.5, 0.4, 0.3]))
    assert a["n"] == 3
    assert a["median_abs_diff_m_per_s"] == pytest.approx(0.05)
    assert a["share_within_10pct"] == pytest.approx(2 / 3)


def test_performance_box_small(tmp_path):
    out = str(tmp_path / "p")
    s = run_performance(out, controls="box", grid=2, duration_s=0.5, workers=0, progress=False,
                        fig3_duration_s=0.3, log=lambda m: None)
    assert s["n_controls"] == 4 and s["finite"] == 4
    for k in ("npz", "csv", "fig7", "box_maps", "fig3", "summary"):
        assert os.path.getsize(s["files"][k]) > 0, k
    with open(s["files"]["summary"]) as f:
        assert json.load(f)["n_controls"] == 4
    assert "reduced_vs_full_speed" not in s      # only for fixed-point controls
    assert len(s["fig3"]) == 3


def test_most_stable_fit_set():
    u = np.linspace(0.1, 1.0, 10)
    y = cube.cube_impulse_per_distance_Ns(u, 0.3)
    eig = np.array([0.1, 0.2, 0.9, 0.9, 0.9, 0.9, 0.9, 0.9, 0.9, 1.3])
    m = figures.most_stable(u, y, eig, fraction=0.2)
    assert list(np.nonzero(m)[0]) == [0, 1]
    assert not figures.most_stable(u, y, None).any()
