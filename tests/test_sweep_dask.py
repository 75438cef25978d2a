"""Dask path of the sweep runner equals the local path (small in-process LocalCluster)."""
import numpy as np
import pytest

distributed = pytest.importorskip("dask.distributed", reason="dask[distributed] is a declared dependency")

from analysis.sweep import OUT_KEYS, SweepError, SweepOptions, box_controls, run_sweep  # noqa: E402


def test_dask_equals_local(tmp_path):
    c = box_controls(3)
    T, dz = c["T_Nm"][:6], c["dzeta_lim_Nms"][:6]
    opts = SweepOptions(duration_s=0.5)
    local = run_sweep(T, dz, opts, workers=0, chunk_size=2, progress=False)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        seen = []
        r = run_sweep(T, dz, opts, scheduler=client, chunk_size=2, progress=False,
                      out_dir=str(tmp_path / "d"), on_chunk=lambda i, d, n: seen.append(i))
        # the address path (what --scheduler uses) goes through the same chunk function
        r2 = run_sweep(T[:2], dz[:2], opts, scheduler=cluster.scheduler_address, chunk_size=1,
                       progress=False)
    assert sorted(seen) == [0, 1, 2]
    assert r["info"]["backend"].startswith("dask")
    for k in OUT_KEYS:
        np.testing.assert_array_equal(r[k], local[k], err_msg=k)
        np.testing.assert_array_equal(r2[k], local[k][:2], err_msg=k)


def test_bad_scheduler_argument():
    with pytest.raises(SweepError, match="scheduler"):
        run_sweep([0.2], [0.05], SweepOptions(duration_s=0.1), scheduler=42, progress=False)
