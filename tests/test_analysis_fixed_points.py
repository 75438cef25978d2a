"""Fixed points (Fig. 4) and their stability (Fig. 5a) on small grids."""
import numpy as np
import pytest

from analysis import fixed_points, stability
from analysis.baseline import fmincon_like, scipy_return_map
from analysis.reduced.params import TABLE_I
from analysis.reduced.return_map import ENERGY_BELOW_POSTURE, OK, return_map
from analysis.reduced.shapes import OffsetDisc
from analysis.reduced.stance import potential_J


@pytest.fixture(scope="module")
def grid8():
    return fixed_points.fixed_point_grid(8, 8)


def test_grid_solves_every_feasible_point(grid8):
    ok = grid8["reason"] == OK
    assert ok.sum() >= 20
    sh, P = OffsetDisc().vector, TABLE_I.as_array()
    need = np.vectorize(lambda phi: potential_J(sh, P, phi))(grid8["phi_rad"])
    below = grid8["energy_J"] <= need
    # white area = energy below what the posture needs, and nothing else on this grid
    assert np.array_equal(grid8["reason"] == ENERGY_BELOW_POSTURE, below)
    assert np.all(ok | below)
    assert np.nanmax(grid8["residual"]) < 1e-9
    assert np.all(grid8["T_Nm"][ok] > 0) and np.all(grid8["dzeta_Nms"][ok] > 0)


def test_fixed_points_map_to_themselves(grid8):
    ok = np.argwhere(grid8["reason"] == OK)
    for i, j in ok[:: max(1, len(ok) // 6)]:
        z0 = np.array([grid8["phi_rad"][i, j], grid8["dphi0_rad_s"][i, j]])
        beta = (grid8["T_Nm"][i, j], grid8["dzeta_Nms"][i, j])
        z = z0.copy()
        for _ in range(3):  # iterating the map stays at the fixed point
            z = return_map(*z, *beta)["z1"]
        assert np.allclose(z, z0, atol=1e-8)
        # and the independent SciPy implementation agrees it is a fixed point
        assert np.allclose(scipy_return_map(*z0, *beta), z0, atol=1e-6)


def test_jacobian_matches_finite_differences(grid8):
    ok = np.argwhere(grid8["reason"] == OK)
    for i, j in ok[:: max(1, len(ok) // 5)]:
        args = (grid8["phi_rad"][i, j], grid8["dphi0_rad_s"][i, j], grid8["T_Nm"][i, j], grid8["dzeta_Nms"][i, j])
        A = stability.jacobian(*args)
        assert np.allclose(A, grid8["A"][i, j], rtol=1e-12, atol=1e-12)
        assert np.allclose(A, stability.jacobian_fd(*args), rtol=1e-5, atol=1e-5)
        assert grid8["max_abs_eig"][i, j] == pytest.approx(np.abs(np.linalg.eigvals(A)).max(), rel=1e-12)


def test_eigenvalues_predict_local_behaviour(grid8):
    ok = grid8["reason"] == OK
    i, j = np.unravel_index(np.nanargmin(np.where(ok, grid8["max_abs_eig"], np.nan)), ok.shape)
    lam = grid8["max_abs_eig"][i, j]
    assert lam < 0.95
    z0 = np.array([grid8["phi_rad"][i, j], grid8["dphi0_rad_s"][i, j]])
    beta = (grid8["T_Nm"][i, j], grid8["dzeta_Nms"][i, j])
    z = z0 + np.array([1e-4, 0.0])
    for _ in range(30):
        z = return_map(*z, *beta)["z1"]
    assert np.linalg.norm(z - z0) < 1e-4 * (lam ** 30) * 50 + 1e-9


def test_newton_agrees_with_fmincon_like_baseline(grid8):
    ok = np.argwhere(grid8["reason"] == OK)
    i, j = ok[len(ok) // 2]
    beta, cost, _ = fmincon_like(grid8["phi_rad"][i, j], grid8["dphi0_rad_s"][i, j])
    assert cost < 1e-5
    assert np.allclose(beta, [grid8["T_Nm"][i, j], grid8["dzeta_Nms"][i, j]], rtol=1e-3)


def test_classification_stable_points_are_period_one(grid8):
    sel = (grid8["reason"] == OK) & (grid8["max_abs_eig"] < 0.9)
    assert sel.any()
    cls = stability.classify_unstable(grid8, n_cycles=80, which="all")
    assert np.all(cls[sel] == 1)
    assert np.all(cls[grid8["reason"] != OK] == stability.CLASS_NONE)


def test_unstable_points_leave_the_fixed_point():
    res = fixed_points.fixed_point_grid(12, 12)
    un = res["max_abs_eig"] > 1.0
    assert un.any()
    cls = stability.classify_unstable(res, n_cycles=120)
    assert np.all(cls[un] != 1)           # unstable fixed points are not re-found by iteration
    assert np.all(cls[~un] == stability.CLASS_NONE)
    assert set(np.unique(cls[un])) <= set(range(2, stability.MAX_PERIOD + 1)) | {-1, -3}


def test_npz_roundtrip(tmp_path, grid8):
    p = tmp_path / "fp.npz"
    fixed_points.save_npz(grid8, p)
    back = fixed_points.load_npz(p)
    for key in ("phi_rad", "energy_J", "T_Nm", "dzeta_Nms", "residual", "reason", "eig", "max_abs_eig"):
        assert np.array_equal(back[key], grid8[key], equal_nan=True)
    assert any("posture" in s for s in back["reason_legend"])


@pytest.mark.parametrize("kw, match", [
    (dict(phi_range_rad=(-0.5, 0.2)), "take-off angles"), (dict(energy_range_J=(0.3, 0.1)), "energy range"),
    (dict(n_phi=1), "grid"),
])
def test_grid_rejects_bad_ranges(kw, match):
    args = dict(n_phi=4, n_E=4)
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        fixed_points.fixed_point_grid(**args)
