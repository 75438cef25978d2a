"""Sweep engine: controls (T, dzeta_lim) split into chunks, each chunk one
simulate_batch call, run in-process, on a local process pool or on a Dask
cluster (backends.py) (the same chunk function everywhere), stored as it finishes so an
interrupted sweep resumes where it stopped.

Every robot of a chunk is independent (simulate_batch has no cross-robot
reduction), so results do not depend on chunking, backend or thread count:
they are bit-identical to one direct simulate_batch call.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from analysis.progress import bar

from .backends import DEFAULT_THREADS, DEFAULT_WORKERS, _backend_name, make_backend
from .chunk import ChunkResult, FloatArray, run_chunk
from .options import OUT_KEYS, SweepError, SweepOptions
from .store import ChunkStore, write_csv, write_npz

DEFAULT_CHUNK = 64

__all__ = ["DEFAULT_CHUNK", "DEFAULT_THREADS", "DEFAULT_WORKERS", "OUT_KEYS", "SweepError", "SweepOptions",
           "chunk_bounds", "make_backend", "run_chunk", "run_sweep", "write_outputs"]


def check_controls(T_Nm: npt.ArrayLike, dzeta_lim_Nms: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """The controls as flat float arrays of one length; SweepError for unusable ones."""
    T = np.ascontiguousarray(T_Nm, dtype=float).ravel()
    dz = np.ascontiguousarray(dzeta_lim_Nms, dtype=float).ravel()
    if T.shape != dz.shape:
        raise SweepError("T_Nm and dzeta_lim_Nms differ in length (%d != %d)" % (T.size, dz.size))
    if T.size == 0:
        raise SweepError("no controls to sweep")
    if not (np.all(np.isfinite(T)) and np.all(np.isfinite(dz))):
        raise SweepError("controls must be finite (drop controls without a fixed point first)")
    if np.any(dz <= 0.0):
        raise SweepError("dzeta_lim_Nms must be > 0 Nms")
    return T, dz


def chunk_bounds(n: int, chunk_size: int) -> list[tuple[int, int]]:
    """[(start, stop)] covering range(n) in chunks of chunk_size."""
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer)) or chunk_size < 1:
        raise SweepError("chunk_size must be an int >= 1, got %r" % (chunk_size,))
    return [(a, min(a + int(chunk_size), n)) for a in range(0, n, int(chunk_size))]


def fingerprint(T: FloatArray, dz: FloatArray, opts: SweepOptions, chunk_size: int) -> str:
    """Hash of everything that decides the chunk results (hex, 16 chars)."""
    h = hashlib.sha256()
    h.update(T.tobytes())
    h.update(dz.tobytes())
    h.update(json.dumps(opts.as_dict(), sort_keys=True).encode())
    h.update(str(int(chunk_size)).encode())
    return h.hexdigest()[:16]


def run_sweep(T_Nm: npt.ArrayLike, dzeta_lim_Nms: npt.ArrayLike, options: SweepOptions | None = None,
              out_dir: str | None = None, chunk_size: int = DEFAULT_CHUNK, workers: int | None = None,
              threads: int | None = None, scheduler: Any = None, progress: bool = True,
              on_chunk: Callable[[int, int, int], object] | None = None,
              extra: Mapping[str, npt.ArrayLike] | None = None, overwrite: bool = False,
              meta: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Run all controls; returns a dict of arrays (T_Nm, dzeta_lim_Nms, extra columns,
    OUT_KEYS) and "info" (dict: chunks, ran_chunks, reused_chunks, wall_s, ...).

    out_dir: if given, each finished chunk is stored there at once and chunks
    already stored by an earlier (interrupted) run of the same sweep are reused;
    the merged sweep.npz and sweep.csv are written at the end.
    on_chunk(index, n_done, n_total): called after each chunk is stored; an
    exception raised there stops the sweep (pending chunks are cancelled).
    extra: dict of per-control arrays carried into the outputs (e.g. max_abs_eig).
    """
    T, dz = check_controls(T_Nm, dzeta_lim_Nms)
    opts = options if options is not None else SweepOptions()
    if not isinstance(opts, SweepOptions):
        raise SweepError("options must be a SweepOptions")
    extra_cols = _extra_columns(extra, T.size)
    bounds = chunk_bounds(T.size, chunk_size)
    fp = fingerprint(T, dz, opts, chunk_size)
    store, done = _open_store(out_dir, fp, T.size, chunk_size, len(bounds), opts, overwrite)
    parts: dict[int, ChunkResult] = {i: store.load(i) for i in sorted(done)} if store is not None else {}
    todo = [i for i in range(len(bounds)) if i not in done]
    od = opts.as_dict()
    bar = _bar(T.size, progress, sum(bounds[i][1] - bounds[i][0] for i in done))
    t0 = time.perf_counter()
    backend = make_backend(workers, threads, scheduler) if todo else None
    try:
        if backend is not None:
            jobs = [(i, T[a:b], dz[a:b], od) for i, (a, b) in ((i, bounds[i]) for i in todo)]
            _collect(backend.run(jobs), parts, store, bar, bounds, on_chunk)
    finally:
        if backend is not None:
            backend.close()
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    out: dict[str, Any] = {"T_Nm": T, "dzeta_lim_Nms": dz}
    out.update(extra_cols)
    for k in OUT_KEYS:
        out[k] = np.concatenate([parts[i][k] for i in range(len(bounds))])
    info = {"n_controls": int(T.size), "chunks": len(bounds), "chunk_size": int(chunk_size),
            "ran_chunks": sorted(todo), "reused_chunks": sorted(done), "wall_s": wall,
            "chunk_compute_s": float(sum(float(parts[i]["wall_s"]) for i in todo)),
            "robot_steps": int(T.size) * int(round(opts.duration_s / opts.dt_s)),
            "fingerprint": fp, "options": od, "backend": _backend_name(workers, threads, scheduler)}
    if meta:
        info.update(meta)
    if out_dir is not None:
        write_outputs(out_dir, out, info)
    out["info"] = info
    return out


def _extra_columns(extra: Mapping[str, npt.ArrayLike] | None, n: int) -> dict[str, np.ndarray]:
    """The extra per-control columns as flat float arrays, each of ``n`` values."""
    extra_cols = {k: np.asarray(v, dtype=float).ravel() for k, v in (extra or {}).items()}
    for k, v in extra_cols.items():
        if v.size != n:
            raise SweepError("extra column %r has %d values for %d controls" % (k, v.size, n))
    return extra_cols


def _open_store(out_dir: str | None, fp: str, n_controls: int, chunk_size: int, n_chunks: int,
                opts: SweepOptions, overwrite: bool) -> tuple[ChunkStore | None, set[int]]:
    """The chunk store in ``out_dir`` (None: no folder, nothing stored) and the indices
    of the chunks an earlier run of the same sweep (fingerprint ``fp``) already stored."""
    if out_dir is None:
        return None, set()
    os.makedirs(out_dir, exist_ok=True)
    store = ChunkStore(out_dir, fp, {"n_controls": int(n_controls), "chunk_size": int(chunk_size),
                                     "n_chunks": n_chunks, "options": opts.as_dict()},
                       overwrite=overwrite)
    return store, store.done() & set(range(n_chunks))


def _collect(results: Iterable[tuple[int, ChunkResult]], parts: dict[int, ChunkResult],
             store: ChunkStore | None, bar: Any, bounds: Sequence[tuple[int, int]],
             on_chunk: Callable[[int, int, int], object] | None) -> None:
    """Take each finished chunk as it comes: store it, keep it in ``parts``, advance
    the progress bar by its controls and tell ``on_chunk``."""
    for idx, res in results:
        if store is not None:
            store.save(idx, res)
        parts[idx] = res
        if bar is not None:
            bar.update(bounds[idx][1] - bounds[idx][0])
        if on_chunk is not None:
            on_chunk(idx, len(parts), len(bounds))


def write_outputs(out_dir: str, arrays: Mapping[str, Any], info: Mapping[str, Any]) -> None:
    """sweep.npz (all arrays + meta) and sweep.csv (one row per control)."""
    arrays = {k: v for k, v in arrays.items() if k != "info"}
    write_npz(os.path.join(out_dir, "sweep.npz"), arrays, info)
    write_csv(os.path.join(out_dir, "sweep.csv"), arrays)


def _bar(total, progress, initial):
    return bar(total, "sweep", "controls", enabled=progress, initial=initial, tqdm_unit="ctrl")
