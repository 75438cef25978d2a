"""The fixed-point grid and the stability classification cut into chunks for their
progress give the same bits as one call, and as main's code before the cut
(tests/vectors/fixed_points_main_16x14.npz, written by main at 804f3e3 with
fixed_point_grid(16, 14) and classify_unstable(n_cycles=60), unstable and all points)."""

import os
import subprocess
import sys

import numpy as np
import pytest

from analysis import fixed_points, stability

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MAIN = os.path.join(ROOT, "tests", "vectors", "fixed_points_main_16x14.npz")


def _same_bits(a, b):
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


@pytest.fixture(scope="module")
def grids():
    return {rows: fixed_points.fixed_point_grid(16, 14, chunk_rows=rows) for rows in (1, 3, 14, 1000)}


def test_any_chunk_of_rows_gives_the_same_bits(grids):
    one_call = grids[1000]  # every row in one call: the shape of the code before the cut
    assert (one_call["reason"] == 0).sum() > 50
    for rows, res in grids.items():
        assert sorted(res) == sorted(one_call)
        differing = [k for k in res if k != "elapsed_s" and not _same_bits(res[k], one_call[k])]
        assert not differing, "chunk_rows=%d differs in %s" % (rows, differing)


def test_the_grid_and_the_classes_are_mains_bit_for_bit(grids):
    with np.load(MAIN) as f:
        main = {k: f[k] for k in f.files}
    res = grids[3]
    assert sorted(k for k in res if k != "elapsed_s") == sorted(k for k in main if not k.endswith("_class"))
    differing = [k for k in res if k != "elapsed_s" and not _same_bits(res[k], main[k])]
    assert not differing, differing
    for name, which in (("unstable_class", "unstable"), ("all_class", "all")):
        for step in (1, 4, None):
            cls = stability.classify_unstable(res, n_cycles=60, which=which, chunk_points=step)
            assert _same_bits(cls, main[name]), (name, step)
    assert (main["unstable_class"] != 0).sum() >= 5 and (main["all_class"] != 0).sum() > 100


def test_a_lost_warm_start_would_be_seen(grids):
    """The comparisons above can fail: rows started cold, as a chunk that lost the seed
    column would start them, land on other bits (or other fixed points)."""
    import math

    from analysis.reduced.params import TABLE_I
    from analysis.reduced.return_map import STANCE_DT_S
    from analysis.reduced.shapes import OffsetDisc

    phis = np.linspace(*fixed_points.PHI_RANGE_RAD, 16)
    Es = np.linspace(*fixed_points.ENERGY_RANGE_J, 14)
    out = np.full((14, 16, fixed_points.NOUT), math.nan)
    no_seed = np.full(14, math.nan)
    fixed_points._rows(OffsetDisc().vector, TABLE_I.as_array(), phis, Es, out, 0, 14, 8, no_seed, no_seed,
                       STANCE_DT_S, fixed_points.TOL, fixed_points.MAXIT)
    warm = fixed_points.fixed_point_grid(16, 14, repair_passes=0)
    cold = fixed_points._pack(out, phis, Es, 0.0)
    assert not _same_bits(cold["T_Nm"], warm["T_Nm"])


@pytest.mark.parametrize("argv, line", [
    (["fixed-points", "--grid", "8"], "fixed points: 8 / 8 energy rows (100 %)"),
    (["fixed-points", "--grid", "8", "--with-stability"], "stability: "),
])
def test_progress_in_a_pipe_is_plain_lines(tmp_path, argv, line):
    r = subprocess.run([sys.executable, "-m", "robbit"] + argv + ["--out", str(tmp_path)], cwd=ROOT,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "\r" not in r.stderr and line in r.stderr
    r = subprocess.run([sys.executable, "-m", "robbit", "stability", "--in", str(tmp_path), "--cycles", "20"],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    last = [ln for ln in r.stderr.splitlines() if ln.startswith("stability: ") and " / " in ln][-1]
    n = last.split()[1]
    assert last.startswith("stability: %s / %s points (100 %%)" % (n, n)) and "\r" not in r.stderr
    quiet = subprocess.run([sys.executable, "-m", "robbit", "stability", "--in", str(tmp_path), "--cycles", "20",
                            "--no-progress"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert quiet.returncode == 0 and " / " not in quiet.stderr
