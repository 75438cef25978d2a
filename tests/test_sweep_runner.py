"""Sweep runner: equality with simulate_batch, chunking/pool invariance, resume."""
import os

import numpy as np
import pytest

from sim_plant.physics import Ellipse, simulate_batch
from analysis.sweep import (OUT_KEYS, SweepError, SweepMismatchError, SweepOptions, SweepStoreError,
                             box_controls, chunk_bounds, read_npz, run_sweep)

OPTS = SweepOptions(duration_s=1.0, resume="touchdown")


@pytest.fixture(scope="module")
def controls():
    c = box_controls(3)
    # 9 controls, skip one so the count is not a multiple of the chunk sizes used
    return c["T_Nm"][:8], c["dzeta_lim_Nms"][:8]


@pytest.fixture(scope="module")
def direct(controls):
    T, dz = controls
    return simulate_batch(T, dz, duration_s=1.0, dt_s=2e-4, pause_s=0.1, resume="touchdown")


def assert_same(res, ref, keys=OUT_KEYS):
    for k in keys:
        np.testing.assert_array_equal(res[k], ref[k], err_msg=k)


def test_runner_equals_direct_simulate_batch(controls, direct):
    T, dz = controls
    r = run_sweep(T, dz, OPTS, workers=0, chunk_size=3, progress=False)
    assert_same(r, direct)
    np.testing.assert_array_equal(r["T_Nm"], T)
    assert r["info"]["chunks"] == 3 and r["info"]["ran_chunks"] == [0, 1, 2]
    # the runs moved: the comparison is not between two arrays of zeros
    assert np.sum(r["engagements"]) > 5 and np.any(np.abs(r["x_final_m"]) > 0.01)


def test_options_reach_the_kernel(controls, direct):
    T, dz = controls
    r = run_sweep(T, dz, SweepOptions(duration_s=1.0, resume="pause", pause_s=0.05), workers=0,
                  progress=False)
    ref = simulate_batch(T, dz, duration_s=1.0, resume="pause", pause_s=0.05)
    assert_same(r, ref)
    assert not np.array_equal(r["x_final_m"], direct["x_final_m"])


def test_ellipse_shape_option():
    o = SweepOptions(duration_s=0.5, shape=("ellipse", 0.15, 0.05, 0.0, 0.0))
    r = run_sweep([0.38], [0.052], o, workers=0, progress=False)
    ref = simulate_batch([0.38], [0.052], duration_s=0.5, resume="touchdown", shape=Ellipse(0.15, 0.05))
    assert_same(r, ref)


def test_process_pool_and_chunking_do_not_change_results(controls, direct):
    T, dz = controls
    r = run_sweep(T, dz, OPTS, workers=2, threads=1, chunk_size=3, progress=False)
    assert_same(r, direct)
    r1 = run_sweep(T, dz, OPTS, workers=1, threads=2, chunk_size=8, progress=False)
    assert_same(r1, direct)


def test_resume_after_interruption_runs_only_missing_chunks(controls, direct, tmp_path):
    T, dz = controls
    out = str(tmp_path / "sw")
    seen = []

    def stop_after_two(idx, n_done, n_total):
        seen.append(idx)
        if n_done == 2:
            raise KeyboardInterrupt("simulated interruption")

    with pytest.raises(KeyboardInterrupt):
        run_sweep(T, dz, OPTS, out_dir=out, workers=0, chunk_size=2, progress=False,
                  on_chunk=stop_after_two)
    stored = sorted(os.listdir(os.path.join(out, "chunks")))
    assert stored == ["chunk_00000.npz", "chunk_00001.npz"]
    assert not os.path.exists(os.path.join(out, "sweep.npz"))
    # a stale temp file of a killed writer is not a chunk
    open(os.path.join(out, "chunks", ".tmp_deadbeef"), "wb").close()
    again = []
    r = run_sweep(T, dz, OPTS, out_dir=out, workers=0, chunk_size=2, progress=False,
                  on_chunk=lambda i, d, n: again.append(i))
    assert sorted(again) == [2, 3]
    assert r["info"]["reused_chunks"] == [0, 1] and r["info"]["ran_chunks"] == [2, 3]
    assert_same(r, direct)
    arrays, meta = read_npz(os.path.join(out, "sweep.npz"))
    assert_same(arrays, direct)
    # a third run reuses everything and runs nothing
    r3 = run_sweep(T, dz, OPTS, out_dir=out, workers=0, chunk_size=2, progress=False,
                   on_chunk=lambda i, d, n: pytest.fail("nothing should run"))
    assert r3["info"]["ran_chunks"] == []
    assert_same(r3, direct)


def test_resume_refuses_a_different_sweep(controls, tmp_path):
    T, dz = controls
    out = str(tmp_path / "sw")
    run_sweep(T[:2], dz[:2], SweepOptions(duration_s=0.2), out_dir=out, workers=0, progress=False)
    with pytest.raises(SweepMismatchError, match="different sweep"):
        run_sweep(T[:2], dz[:2], SweepOptions(duration_s=0.3), out_dir=out, workers=0, progress=False)
    r = run_sweep(T[:2], dz[:2], SweepOptions(duration_s=0.3), out_dir=out, workers=0, progress=False,
                  overwrite=True)
    assert r["info"]["ran_chunks"] == [0]


def test_corrupt_chunk_is_a_named_error(controls, tmp_path):
    T, dz = controls
    out = str(tmp_path / "sw")
    run_sweep(T[:4], dz[:4], SweepOptions(duration_s=0.2), out_dir=out, workers=0, chunk_size=2,
              progress=False)
    with open(os.path.join(out, "chunks", "chunk_00001.npz"), "wb") as f:
        f.write(b"not a zip")
    with pytest.raises(SweepStoreError, match="chunk_00001.npz.*delete it"):
        run_sweep(T[:4], dz[:4], SweepOptions(duration_s=0.2), out_dir=out, workers=0, chunk_size=2,
                  progress=False)


@pytest.mark.parametrize("T, dz, match", [
    ([0.1, np.nan], [0.05, 0.05], "finite"),
    ([0.1], [0.05, 0.06], "differ in length"),
    ([0.1], [0.0], "> 0"),
    ([], [], "no controls"),
])
def test_bad_controls(T, dz, match):
    with pytest.raises(SweepError, match=match):
        run_sweep(T, dz, OPTS, workers=0, progress=False)


@pytest.mark.parametrize("kw, match", [
    ({"resume": "never"}, "resume"), ({"dt_s": 1.0}, "dt_s"), ({"duration_s": -1.0}, "duration_s"),
    ({"shape": ("square", 1.0)}, "shape"), ({"duration_s": float("nan")}, "duration_s"),
])
def test_bad_options(kw, match):
    with pytest.raises(SweepError, match=match):
        SweepOptions(**kw)


def test_bad_backend_settings(controls):
    T, dz = controls
    with pytest.raises(SweepError, match="chunk_size"):
        run_sweep(T, dz, OPTS, chunk_size=0, workers=0, progress=False)
    with pytest.raises(SweepError, match="workers"):
        run_sweep(T, dz, OPTS, workers=-1, progress=False)
    with pytest.raises(SweepError, match="threads"):
        run_sweep(T, dz, OPTS, workers=0, threads=0, progress=False)


def test_chunk_bounds_cover_everything_once():
    for n, c in ((1, 1), (7, 3), (9, 3), (10, 64)):
        b = chunk_bounds(n, c)
        idx = np.concatenate([np.arange(a, z) for a, z in b])
        np.testing.assert_array_equal(idx, np.arange(n))
        assert all(z - a <= c for a, z in b)


def test_box_controls_span_the_experiment_range():
    c = box_controls(4)
    assert c["T_Nm"].size == 16
    assert c["T_Nm"].min() == 0.1 and c["T_Nm"].max() == 0.3
    assert c["dzeta_lim_Nms"].min() == 0.04 and c["dzeta_lim_Nms"].max() == 0.07
    assert len({(a, b) for a, b in zip(c["T_Nm"], c["dzeta_lim_Nms"])}) == 16
    with pytest.raises(ValueError):
        box_controls(0)


def test_resume_after_interrupting_a_process_pool(controls, direct, tmp_path):
    T, dz = controls
    out = str(tmp_path / "pool")

    def stop(idx, n_done, n_total):
        raise RuntimeError("stop after the first stored chunk")

    with pytest.raises(RuntimeError, match="first stored chunk"):
        run_sweep(T, dz, OPTS, out_dir=out, workers=1, threads=2, chunk_size=2, progress=False,
                  on_chunk=stop)
    stored = sorted(int(n[6:11]) for n in os.listdir(os.path.join(out, "chunks")) if n.startswith("chunk_"))
    assert len(stored) == 1
    r = run_sweep(T, dz, OPTS, out_dir=out, workers=1, threads=2, chunk_size=2, progress=False)
    assert r["info"]["reused_chunks"] == stored
    assert sorted(r["info"]["ran_chunks"] + stored) == [0, 1, 2, 3]
    assert_same(r, direct)
